# The real car over ROS 2 Jazzy (envs/ros/car.py). Needs the ROS extra: bash scripts/setup_ros.sh.
# The vehicle block (actuator limits that every command is clipped to, l_r) is inherited from env/sim
# (set it to your car's identified values); env/sim's simulator keys (dt, effects, lidar) are used only
# by the simulator bridge `python -m envs.ros.sim_node`. The odometry pose must be in the frame of the
# track files (conf/track): the map frame of your localisation = the track CSVs' frame.
defaults:
  - sim
  - _self_

name: ros
ros:
  node_name: residual_racing_car
  domain_id: null             # null: ROS_DOMAIN_ID from the environment
  use_sim_time: false         # true: follow /clock (a ROS simulator's time) instead of the wall clock
  topics:
    odom: /car_state/odom     # nav_msgs/Odometry: pose in the map frame, twist in the car frame
    scan: /scan               # sensor_msgs/LaserScan
    drive: /drive             # ackermann_msgs/AckermannDriveStamped, published at the control rate (40 Hz)
  qos:                        # a preset (sensor_data, default, system_default, best_available) or a mapping
    odom: {reliability: best_effort, depth: 5}   # best effort matches reliable and best-effort publishers
    scan: sensor_data
    drive: {reliability: reliable, depth: 10}
  map_frame: map             # odometry header.frame_id must be this (the track files' frame); "": accept any
  scan_frame: ""             # LaserScan header.frame_id must be this (e.g. laser); "": accept any
  base_frame: base_link
  twist_frame: child          # child: twist in the car frame (REP 105); parent: in the map frame
  rear_axle_offset: null      # pose point -> rear axle [m]; null: vehicle.l_r (pose at the CG); 0 for a base_link at the rear axle
  stale_odom_s: 0.1           # older (or NaN/inf) odometry: stop, episode truncated
  command_timeout_s: 0.2      # no command from the control loop this long: stop
  guard_timeout_s: 0.4        # pipeline.ros_run's guard: no command on the drive topic this long (driving process dead?): stop
  wait_for_data_s: 10.0       # at start (no odometry seen yet): wait this long for fresh odometry
  reconnect_timeout_s: 300.0  # after a fault (car silent: battery swap, 30-120 s): wait this long, same battery; null: forever
  clock_jump_tolerance_s: 0.05  # odometry stamp or clock (/clock with use_sim_time) going back by more: fault, stop
  wait_for_scan: true
