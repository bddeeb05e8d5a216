# @package _global_
# RL-MAP: the residual policy on top of MAP (one arm of +experiment=controllers).
defaults:
  - override /controller: map
