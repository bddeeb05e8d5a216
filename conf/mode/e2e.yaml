# @package _global_
# End-to-end RL: the policy commands steering and speed itself, with the speed curriculum alpha;
# the recovery controller (PP at reduced speed) drives back to the raceline after a terminal.
rl:
  mode: e2e
