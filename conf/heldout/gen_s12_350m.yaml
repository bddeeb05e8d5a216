# @package _global_
# A held-out track of the generalist's zero-shot deployments (+experiment=generalist_zero_shot): the generated
# circuit of seed 12, 350 m, not in the pretraining pool (pretrain.tracks: seeds 1000-1023).
defaults:
  - override /track: generated

track:
  seed: 12
  length: 350
