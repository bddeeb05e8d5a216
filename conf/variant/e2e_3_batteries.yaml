# @package _global_
# E2E: no base controller, the policy commands steering and speed (speed curriculum, PP recovery);
# three batteries in one run with a deployment after each, so the one-battery row and the extended
# row of the paper's E2E (29 and 82 min on the car) come from the same run (+experiment=controllers).
defaults:
  - override /controller: none
  - override /mode: e2e

batteries: 3
