# @package _global_
# E2E: no base controller, the policy commands steering and speed (speed curriculum, PP recovery);
# three batteries in one run with a deployment after each, so the one-battery row and the extended
# row of the paper's E2E come from the same run (+experiment=controllers). The paper's E2E drove
# 29 min, then 82 min in all: batteries of 27.3 min give 27.3 and 82 min.
defaults:
  - override /controller: none
  - override /mode: e2e

batteries: 3
minutes: 27.3
