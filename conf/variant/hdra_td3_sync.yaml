# @package _global_
# Ablation arm HDRA+TD3, Sync: acting and updating in one loop (+experiment=ablation). In this
# simulator the loop keeps the 3.2 updates per env step (no wall clock to block), so unlike on the
# car it does not train at a third of the update rate (add algo.utd=1.07 for a third).
algo:
  async: false
  n_step: 3
  hdra: true
