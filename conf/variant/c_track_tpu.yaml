# @package _global_
# Condition: C-track, TPU tires (+experiment=seeds).
defaults:
  - override /track: c_track
  - override /tires: tpu

minutes: 33.1   # the paper's T, C-track TPU, combined over its 3 seeds (Table 5); minutes=... on the command line overrides
