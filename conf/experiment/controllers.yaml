# @package _global_
# The paper's controller comparison (Fig. 3, Table 4): RL-PP, RL-MAP, RL-FTG and E2E on the C-track
# with Turbo tires, one battery each of the paper's T for the arm (conf/variant/: RL-MAP 20.4, RL-PP
# 28.2, RL-FTG 34.8 min); E2E drives three batteries of 27.3 min in the same run (the paper's 29 and
# 82 min), deployed after each (conf/variant/e2e_3_batteries.yaml).
# Every run deploys its base controller alongside (PP, MAP, FTG; MAP for E2E).
#   python -m pipeline.train -m +experiment=controllers
#   python -m pipeline.report sweeps/controllers/<time>
defaults:
  - override /track: c_track
  - override /tires: turbo

seed: 0
# minutes: not set here: the sweep composes each +variant before this file, so a value here would
# override the arms' own

hydra:
  sweep:
    dir: sweeps/controllers/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:runtime.choices.variant}_s${seed}
  sweeper:
    params:
      +variant: rl_pp,rl_map,rl_ftg,e2e_3_batteries
