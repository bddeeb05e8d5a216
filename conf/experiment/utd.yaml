# @package _global_
# What a faster on-board trainer buys (issue: learn faster): RL-MAP on the C-track (Turbo), 20 min, at
# UTD 3.2 (the paper's 32 Hz trainer at 10 Hz acting), 6.4 and 12.8 (a 2x and a 4x faster trainer), 3 seeds.
# Back-pressure holds each UTD in simulation, so the arms differ in updates per minute of driving only;
# the policy is also deployed after 5 and 10 minutes of driving (deploy_at_min) for t_mu over driving time.
#   python -m pipeline.train -m +experiment=utd hydra.launcher.n_jobs=2
#   python -m pipeline.report sweeps/utd/<time>
defaults:
  - override /controller: map

minutes: 20.0
deploy_at_min: [5, 10]

hydra:
  sweep:
    dir: sweeps/utd/${now:%Y-%m-%d_%H-%M-%S}
    subdir: utd${algo.utd}_s${seed}
  sweeper:
    # Seeds outermost: an interrupted sweep has every UTD for its first seeds.
    params:
      seed: 0,1,2
      algo.utd: 3.2,6.4,12.8
