# @package _global_
# An arm of +experiment=generalist_zero_shot (not in its default list): pretrained_filter with safety.last_resort=longest,
# a checked fallback where no candidate is safe (conf/safety/model.yaml):
#   python -m pipeline.evaluate -m +experiment=generalist_zero_shot +zero_shot=map,pretrained_filter_longest
policy: ${checkpoint}
deploy_safety: model
safety:
  heading_margin: 0.05
  last_resort: longest
