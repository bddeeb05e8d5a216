# @package _global_
# Issue #16: the shipped pretrained generalist (pretrained/map_turbo.pt) fine-tuned on board against RL-MAP trained
# from scratch, 3 seeds each, C-track and Y-track (Turbo tires), one 20-min battery; every policy is also deployed
# after 5 and 10 min of driving (deploy_at_min), for lap time against driving time.
#   python -m pipeline.train -m +experiment=generalist
#   python -m pipeline.report sweeps/generalist/<time>
# Zero-shot deployments of the checkpoint (no training) are pipeline.evaluate runs: docs/generalist.md.
defaults:
  - override /controller: map

deploy_at_min: [5, 10]
init_from: ${generalist_init.${arm}}
arm: finetune
generalist_init:
  finetune: pretrained/map_turbo.pt
  scratch: null

hydra:
  sweep:
    dir: sweeps/generalist/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:runtime.choices.variant}_${arm}_s${seed}
  sweeper:
    # Seeds outermost, the two arms innermost: an interrupted sweep has complete pairs for its first seeds.
    params:
      minutes: 20.0    # the issue's battery on both tracks: a sweep parameter, so that it replaces the variants' paper T
      seed: 0,1,2
      +variant: c_track_turbo,y_track_turbo
      arm: finetune,scratch
