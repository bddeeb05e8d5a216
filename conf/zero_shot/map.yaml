# @package _global_
# An arm of +experiment=generalist_zero_shot: the base controller the checkpoint's residual is added to (MAP),
# through the same protocol on the same track and tires: the reference of the policy's "vs base" column.
defaults:
  - override /controller: map

policy: null
