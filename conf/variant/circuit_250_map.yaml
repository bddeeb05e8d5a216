# @package _global_
# RL-MAP on the generated 250 m circuit of +experiment=tracks (track seed 11), one 20-min battery (+experiment=safety).
defaults:
  - override /controller: map
  - override /track: generated

minutes: 20.0
track:
  seed: 11
  length: 250
