# @package _global_
# The default command (`python -m pipeline.train`: RL-MAP, C-track, Turbo tires, one 20-min battery) on
# 10 seeds: does every seed deploy clean? Every run deploys MAP alongside.
#   python -m pipeline.train -m +experiment=default_seeds
#   python -m pipeline.report sweeps/default_seeds/<time>

hydra:
  sweep:
    dir: sweeps/default_seeds/${now:%Y-%m-%d_%H-%M-%S}
    subdir: map_c_track_turbo_s${seed}
  sweeper:
    params:
      seed: range(10)
