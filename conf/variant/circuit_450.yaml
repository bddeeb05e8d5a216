# @package _global_
# A generated 450 m circuit (track seed 13), held out from the controllers' tuning set (+experiment=tracks).
track:
  seed: 13
  length: 450
