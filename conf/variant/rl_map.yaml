# @package _global_
# RL-MAP: the residual policy on top of MAP (one arm of +experiment=controllers).
defaults:
  - override /controller: map

minutes: 20.4   # the paper's T for RL-MAP (Table 4); minutes=... on the command line overrides
