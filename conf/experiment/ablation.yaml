# @package _global_
# The paper's ablation (Fig. 6, Table 7): E2E on the C-track (Turbo tires), 40 min of driving in one
# battery, 5 seeds x {HDRA+TD3 async, HDRA+TD3 sync, TD1 async, TD3 async} (conf/variant/); judged on
# the training itself (laps, violations and lap times of the last 3 minutes), so no deployments.
#   python -m pipeline.train -m +experiment=ablation
#   python -m pipeline.report sweeps/ablation/<time>
defaults:
  - override /controller: none
  - override /mode: e2e
  - override /track: c_track
  - override /tires: turbo

minutes: 40.0
deploy: false
baseline: false

hydra:
  sweep:
    dir: sweeps/ablation/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:runtime.choices.variant}_s${seed}
  sweeper:
    # Seeds outermost: an interrupted sweep still has every arm for its first seeds.
    params:
      seed: 0,1,2,3,4
      +variant: hdra_td3_async,hdra_td3_sync,td1_async,td3_async
