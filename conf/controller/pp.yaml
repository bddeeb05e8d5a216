# Pure Pursuit on the raceline (controllers/pure_pursuit.py).
name: pp
lookahead_gain: 0.6
lookahead_offset: -0.165
lookahead_min: 0.8
lookahead_max: 5.0
speed_lookahead_time: 0.25
speed_scale: 1.0
lat_err_speed_gain: 0.5
curvy_kappa: 0.3
steer_rate_limit: 0.4
