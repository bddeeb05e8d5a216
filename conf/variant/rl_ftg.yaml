# @package _global_
# RL-FTG: the residual policy on top of Follow-the-Gap (one arm of +experiment=controllers).
defaults:
  - override /controller: ftg
