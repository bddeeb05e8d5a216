# @package _global_
# Condition: Y-track, Turbo tires (+experiment=seeds).
defaults:
  - override /track: y_track
  - override /tires: turbo

minutes: 22.6   # the paper's T, Y-track Turbo, combined over its 3 seeds (Table 5); minutes=... on the command line overrides
