# @package _global_
# Condition: Y-track, Turbo tires (+experiment=seeds).
defaults:
  - override /track: y_track
  - override /tires: turbo
