# @package _global_
# RL-MAP on long circuits: three generated circuits of 250, 350 and 450 m (conf/variant/circuit_*.yaml, not
# among the circuits the base controllers were tuned on), 3 seeds each, one battery (20 min of driving); every
# run deploys MAP alongside and reports its training violations (events.csv, the report's training table).
#   python -m pipeline.train -m +experiment=tracks
#   python -m pipeline.report sweeps/tracks/<time>
defaults:
  - override /controller: map
  - override /track: generated
  - override /tires: turbo

minutes: 20.0

hydra:
  sweep:
    dir: sweeps/tracks/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:runtime.choices.variant}_s${seed}
  sweeper:
    # Seeds outermost: an interrupted sweep still has every circuit for its first seeds.
    params:
      seed: 0,1,2
      +variant: circuit_250,circuit_350,circuit_450
