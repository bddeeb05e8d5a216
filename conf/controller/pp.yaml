# Pure Pursuit on the raceline (controllers/pure_pursuit.py).
# Tuned with pipeline.tune (docs/baselines_reading.md): fastest clean laps on c_track, y_track and 8 generated
# circuits of 30-450 m, clean also at -10 % grip.
name: pp
lookahead_gain: 0.25
lookahead_offset: -0.165
lookahead_min: 0.5
lookahead_max: 5.0
speed_lookahead_time: 0.25
speed_scale: 1.0
lat_err_speed_gain: 0.5
curvy_kappa: 0.0
steer_rate_limit: 0.4
arc_accel_factor: 2.0   # speed capped where the arc to the look-ahead point asks for more than 2x the plan's peak lateral acceleration (off the line)
