# TPU tires: slippery (static mu ~0.75) and a softer, flatter cornering curve than Turbo:
# lower cornering stiffness (B*C*D) front and rear and a broader peak (E), not just a scaled mu.
name: tpu
mu: 0.75
front: {B: 3.60, C: 1.95, D: 0.650, E: 0.20}
rear: {B: 11.0, C: 1.65, D: 0.620, E: 0.25}
file: null
