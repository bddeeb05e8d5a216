# @package _global_
# Ablation arm TD1, Async: one-step TD targets, no HDRA (+experiment=ablation).
algo:
  async: true
  n_step: 1
  hdra: false
