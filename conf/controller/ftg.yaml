# Follow-the-Gap, reactive and LiDAR only (controllers/ftg.py). Tuned on c_track and y_track with
# turbo tires for the fastest laps that stay clean over 20 seeds of sensor and state noise.
name: ftg
fov_crop_beams: 180           # beams dropped at each end of the 270 deg scan -> the front 180 deg
smoothing_window: 3           # moving average [beams]
max_range: 9.0                # m, ranges clipped to this
disparity_threshold: 0.5      # m, a range jump above this is a disparity ...
safety_border_beams: 40       # ... and its nearer range is extended over this many beams
bubble_radius_max: 5.0        # m, bubble radius (= gap threshold) min(max, track_width/2 + gain * v/v_max)
bubble_speed_gain: 3.0        # m
track_width: 1.6              # m, approximate track width
v_max: 5.75                   # m/s, speed of the fastest tier (v_max_ftg); 6.0 leaves long circuits at -10 % grip
speed_tiers: [0.3, 0.45, 0.8, 1.0]       # x v_max for |angle to the gap| above 30, 10, 3 deg, else
steer_thresholds_deg: [30.0, 10.0, 3.0]
max_steer: 0.4                # rad
steer_rate_limit: 0.2         # rad per tick (40 Hz)
