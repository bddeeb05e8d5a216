# @package _global_
# A generated 250 m circuit (track seed 11), held out from the controllers' tuning set (+experiment=tracks).
track:
  seed: 11
  length: 250
