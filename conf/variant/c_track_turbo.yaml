# @package _global_
# Condition: C-track, Turbo tires (+experiment=seeds).
defaults:
  - override /track: c_track
  - override /tires: turbo

minutes: 21.0   # the paper's T, C-track Turbo, combined over its 3 seeds (Table 5); minutes=... on the command line overrides
