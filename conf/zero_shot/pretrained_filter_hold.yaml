# @package _global_
# An arm of +experiment=generalist_zero_shot (not in its default list): pretrained_filter with safety.hold, braking on
# the car's own line where every scaled proposal fails (conf/safety/model.yaml):
#   python -m pipeline.evaluate -m +experiment=generalist_zero_shot +zero_shot=map,pretrained_filter_hold
policy: ${checkpoint}
deploy_safety: model
safety:
  heading_margin: 0.05
  hold: true
