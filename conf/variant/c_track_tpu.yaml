# @package _global_
# Condition: C-track, TPU tires (+experiment=seeds).
defaults:
  - override /track: c_track
  - override /tires: tpu
