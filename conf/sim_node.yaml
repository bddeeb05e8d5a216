# python -m envs.ros.sim_node: the built-in simulator as a ROS 2 node on the wall clock (odometry,
# LiDAR scans, drive commands on the topics and QoS of env.ros). The vehicle, effects and LiDAR are
# env/sim's, so the same config describes the car's side and the simulator's.
defaults:
  - _self_
  - env: ros
  - track: c_track
  - tires: turbo
  - override hydra/job_logging: stdout   # no log file in the working directory

seed: 0
odom_rate_hz: 50.0     # state estimate rate
scan_rate_hz: 40.0     # LiDAR rate (Hokuyo UST-10LX: 40 Hz)
clock: false           # publish /clock with the simulation time (for use_sim_time on the car)
rate: 1.0              # simulation speed / wall-clock speed (only with clock=true)
duration: null         # s of wall time; null: until Ctrl-C / SIGTERM
stats: null            # write message counts and command latencies as JSON to this file at exit
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
