# @package _global_
# An arm of +experiment=generalist_zero_shot: the checkpoint deployed under the model-based safety filter (a filter
# it never trained with), whose prediction keeps 0.05 rad inside the heading filter's limit: at the limit itself the
# C-track deployment had 55 heading-filter stops in 60 laps (docs/generalist.md).
policy: ${checkpoint}
deploy_safety: model
safety:
  heading_margin: 0.05
