# Built-in lab track (envs/tracks/data/c_track). Override centerline/raceline to use your own files.
name: c_track
centerline: null        # CSV "x_m, y_m, w_tr_right_m, w_tr_left_m"; null = built-in
raceline: null          # CSV "s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2"; null = shipped for the tires, or generated
raceline_margin: 0.3    # m, generated raceline's distance to the boundaries
planning_margin: 0.85   # fraction of the tires' grip limit a generated or re-planned speed profile uses
raceline_speeds: replan # replan: a raceline file's speeds re-planned for the tires along its path; file: kept as given
