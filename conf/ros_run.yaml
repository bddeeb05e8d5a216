# python -m pipeline.ros_run: the on-board system over ROS 2 (env=ros), launch-free. Everything of
# conf/train.yaml applies (controller, track, tires, minutes, resume, sac, algo, deploy_cfg); the car
# runs on its own clock, so the learner runs in realtime mode (wall-clock weight syncs, no back-pressure).
defaults:
  - train
  - override env: ros
  - _self_

task: train            # train: baseline protocol, training, deployment (as pipeline.train);
                       # deploy: drive the trained policy of run_dir through the deployment protocol
run_dir: null          # task=deploy: a training run directory (its config.yaml and learner/checkpoint.pt)
realtime: true
hydra:
  run:
    dir: runs/ros/${task}/${controller.name}_${track.name}_${tires.name}_s${seed}/${now:%Y-%m-%d_%H-%M-%S}
