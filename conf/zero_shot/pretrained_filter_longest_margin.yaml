# @package _global_
# An arm of +experiment=generalist_zero_shot (not in its default list): pretrained_filter_longest with a 0.1 rad
# heading margin, twice pretrained_filter's (conf/safety/model.yaml; docs/generalist.md):
#   python -m pipeline.evaluate -m +experiment=generalist_zero_shot +zero_shot=map,pretrained_filter_longest_margin
policy: ${checkpoint}
deploy_safety: model
safety:
  heading_margin: 0.1
  last_resort: longest
