# @package _global_
# Condition: C-track, Turbo tires (+experiment=seeds).
defaults:
  - override /track: c_track
  - override /tires: turbo
