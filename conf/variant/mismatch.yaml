# @package _global_
# RL-MAP on a car the models do not know (+experiment=safety): the floor grips 10 % less than the tires that
# the raceline, MAP and the safety filter are planned for, and the actuation delay is 40 ms against the 20 ms
# the filter assumes (safety.delay).
defaults:
  - override /controller: map

minutes: 20.4   # as rl_map
env:
  effects:
    mu_scale: 0.9
    actuation_delay: 0.04
