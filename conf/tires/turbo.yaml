# Turbo tires: high grip (static mu ~1.01). Pacejka B, C, D, E identified on a real F1TENTH car.
# To use your own identified tires: tires.file=/path/to/my_tires.yaml (same keys).
name: turbo
mu: 1.01
front: {B: 4.80, C: 2.16, D: 0.650, E: 0.373}
rear: {B: 20.0, C: 1.50, D: 0.618, E: 0.0}
file: null
