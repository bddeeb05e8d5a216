# @package _global_
# A held-out track of the generalist's zero-shot deployments (+experiment=generalist_zero_shot): the built-in
# y_track, not in the pretraining pool (pretrain.tracks.builtin is empty by default).
defaults:
  - override /track: y_track
