# @package _global_
# An arm of +experiment=generalist_zero_shot: the checkpoint deployed as it trained (its own deployment guard,
# the paper's heading filter), never having seen this track.
policy: ${checkpoint}
deploy_safety: null
