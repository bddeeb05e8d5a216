# The built-in simulator (envs/sim). Physics at 1/dt Hz with RK4; controllers tick at 40 Hz.
name: sim
dt: 0.005
vehicle:                      # a real F1TENTH car's identified values (envs/sim/vehicle.py)
  m: 3.54
  I_z: 0.05797
  l_f: 0.162
  l_r: 0.145
  h_cg: 0.014
  width: 0.31
  length: 0.58
  max_steer: 0.4189
  max_steer_rate: 3.2         # rad/s
  steer_time_constant: 0.06   # s, servo first-order lag
  speed_kp: 10.0              # 1/s, P speed loop of the motor controller
  a_max: 7.5                  # m/s^2
  a_min: -8.3
  v_max: 10.0
  load_transfer: true
  v_kin: 0.8                  # purely kinematic below, blended up to v_dyn
  v_dyn: 2.0
effects:                      # sim-to-real effects (envs/sim/car.py SimEffects)
  actuation_delay: 0.02       # s
  noise_pos: 0.01             # m, std of the state estimate
  noise_yaw: 0.005            # rad
  noise_v_x: 0.03             # m/s
  noise_v_y: 0.02
  noise_yaw_rate: 0.03        # rad/s
  mu_scale: 1.0               # grip of the floor against the tires' mu (0.9: 10 % less than planned for)
  randomize_mu: 0.0           # per-episode +- fraction of mu (e.g. 0.05)
  randomize_delay: 0.0        # per-episode +- s
lidar:                        # Hokuyo UST-10LX-like
  n_beams: 1080
  fov: 4.71238898             # 270 deg
  max_range: 10.0
  min_range: 0.06
  noise_std: 0.01
  mount_x: 0.1
  wall_offset: 0.0            # barriers pushed outward from the boundaries [m]
  wall_tolerance: 0.002
