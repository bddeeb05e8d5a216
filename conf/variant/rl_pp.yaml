# @package _global_
# RL-PP: the residual policy on top of Pure Pursuit (one arm of +experiment=controllers).
defaults:
  - override /controller: pp

minutes: 28.2   # the paper's T for RL-PP (Table 4); minutes=... on the command line overrides
