# @package _global_
# RL-FTG: the residual policy on top of Follow-the-Gap (one arm of +experiment=controllers).
defaults:
  - override /controller: ftg

minutes: 34.8   # the paper's T for RL-FTG (Table 4); minutes=... on the command line overrides
