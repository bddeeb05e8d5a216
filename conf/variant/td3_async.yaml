# @package _global_
# Ablation arm TD3, Async: three-step TD targets, no HDRA (+experiment=ablation).
algo:
  async: true
  n_step: 3
  hdra: false
