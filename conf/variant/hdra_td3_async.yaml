# @package _global_
# Ablation arm HDRA+TD3, Async: the full method (+experiment=ablation).
algo:
  async: true
  n_step: 3
  hdra: true
