# @package _global_
# The paper's extended RL-MAP evaluation (Table 2, Table 5, Fig. 10, Fig. 11): RL-MAP from scratch,
# 3 seeds x {C-track Turbo, C-track TPU, Y-track Turbo}, one battery each; every run deploys MAP, and
# the seed-0 run of each condition the MPC reference too (the slowest controller to deploy, ~5 min for
# the protocol on 2 cores; once per condition is its table row).
#   python -m pipeline.train -m +experiment=seeds
#   python -m pipeline.report sweeps/seeds/<time>
defaults:
  - override /controller: map

# minutes: each condition's battery is the paper's T for it (conf/variant/), not set here: a value here
# would override the variant's
references: ${oc.select:references_by_seed.s${seed},${references_by_seed.others}}
references_by_seed:
  s0: [mpc]
  others: []

hydra:
  sweep:
    dir: sweeps/seeds/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:runtime.choices.variant}_s${seed}
  sweeper:
    # Seeds outermost: an interrupted sweep still has every condition for its first seeds.
    params:
      seed: 0,1,2
      +variant: c_track_turbo,c_track_tpu,y_track_turbo
