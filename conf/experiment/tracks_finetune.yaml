# @package _global_
# Issue #11 item 6 with issue #16's generalist: +experiment=tracks's three held-out circuits (250, 350, 450 m),
# RL-MAP fine-tuned on board from the shipped pretrained policy (pretrained/map_turbo.pt, pretrained on other
# generated circuits) instead of from scratch, 3 seeds each, one 20-min battery, deployed after 5 and 10 min too.
#   python -m pipeline.train -m +experiment=tracks_finetune
#   python -m pipeline.report sweeps/tracks_finetune/<time>
defaults:
  - tracks

init_from: pretrained/map_turbo.pt
deploy_at_min: [5, 10]

hydra:
  sweep:
    dir: sweeps/tracks_finetune/${now:%Y-%m-%d_%H-%M-%S}
