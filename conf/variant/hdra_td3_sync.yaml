# @package _global_
# Ablation arm HDRA+TD3, Sync: acting and updating in one loop (+experiment=ablation). On the car
# (and in the paper's real-time ROS simulator) the single loop has to act at 10 Hz between updates
# and reaches a third of the async trainer's update rate (paper, Sec. ablation). This simulator
# waits for the loop, so that limit is modelled here: a third of the 3.2 updates per env step.
# Set algo.utd=3.2 to compare the architectures at equal update rates instead.
algo:
  async: false
  n_step: 3
  hdra: true
  utd: 1.07
