# @package _global_
# The model-based safety filter against the paper's heading filter (safety=model vs safety=heading), 3 seeds each:
# RL-MAP on the C-track (Turbo), the same on a car the models do not know (10 % less grip, 20 ms more delay:
# conf/variant/mismatch.yaml), E2E on the C-track over two 20-min batteries, and RL-MAP on a generated 250 m circuit.
# The filter is on in training and in the deployment (deploy_cfg.safety=null: as in training) and keeps the
# heading filter's limit (safety.heading=true).
#   python -m pipeline.train -m +experiment=safety
#   python -m pipeline.report sweeps/safety/<time>
# The track is train.yaml's (the C-track) unless the arm names one: an override here would replace the arm's.

hydra:
  sweep:
    dir: sweeps/safety/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:runtime.choices.variant}_${hydra:runtime.choices.safety}_s${seed}
  sweeper:
    # Arms outermost, the two settings innermost: an interrupted sweep has complete pairs of its first arms.
    params:
      +variant: rl_map,mismatch,e2e_2_batteries,circuit_250_map
      seed: 0,1,2
      safety: heading,model
