# Pure Pursuit on the raceline (controllers/pure_pursuit.py).
# Tuned with pipeline.tune (see BASELINES.md): fastest clean laps on c_track and y_track, clean also at -10 % grip.
name: pp
lookahead_gain: 0.3
lookahead_offset: -0.165
lookahead_min: 0.5
lookahead_max: 5.0
speed_lookahead_time: 0.25
speed_scale: 0.95
lat_err_speed_gain: 0.5
curvy_kappa: 0.3
steer_rate_limit: 0.4
