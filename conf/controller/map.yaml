# MAP, Model- and Acceleration-based Pursuit (controllers/map.py): PP's look-ahead point and speed
# law, steering from the tire model's steady-state lateral-acceleration table.
# Tuned with pipeline.tune (see BASELINES.md): fastest clean laps on c_track and y_track at the planned
# speed profile (speed_scale <= 1), clean also at -10 % grip.
name: map
# null: the shipped table for the current tires preset (controllers/luts/<tires>.csv); or a CSV path,
# e.g. one generated for your own tires: python -m controllers.map_lut --tires my_tires.yaml --out my_lut.csv
lut: null
lookahead_gain: 0.4
lookahead_offset: -0.165
lookahead_min: 0.8
lookahead_max: 5.0
speed_lookahead_time: 0.25
speed_scale: 1.0
lat_err_speed_gain: 0.5
curvy_kappa: 0.3
steer_rate_limit: 0.4
arc_accel_factor: 2.0   # speed capped where the arc to the look-ahead point asks for more than 2x the plan's peak lateral acceleration (off the line)
