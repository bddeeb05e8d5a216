# @package _global_
# E2E over two batteries of 20 min, deployed after each (+experiment=safety).
defaults:
  - override /controller: none
  - override /mode: e2e

batteries: 2
minutes: 20.0
