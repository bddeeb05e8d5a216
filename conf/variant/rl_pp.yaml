# @package _global_
# RL-PP: the residual policy on top of Pure Pursuit (one arm of +experiment=controllers).
defaults:
  - override /controller: pp
