# @package _global_
# Residual RL: u = u_base + u_RL with the residual bounds of the paper.
rl:
  mode: residual
