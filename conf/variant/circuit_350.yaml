# @package _global_
# A generated 350 m circuit (track seed 12), held out from the controllers' tuning set (+experiment=tracks).
track:
  seed: 12
  length: 350
