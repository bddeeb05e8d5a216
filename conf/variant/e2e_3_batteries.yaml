# @package _global_
# E2E: no base controller, the policy commands steering and speed (speed curriculum, PP recovery);
# three batteries in one run with a deployment after each, so the one-battery row and the extended
# row of the paper's E2E come from the same run (+experiment=controllers). The paper's T: 28.8 min,
# then 81.7 min in all; batteries have one length per run, and 27.3 min gives 27.3 and 81.9 min.
defaults:
  - override /controller: none
  - override /mode: e2e

batteries: 3
minutes: 27.3
