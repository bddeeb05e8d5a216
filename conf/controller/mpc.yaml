# MPC, the paper's reference controller (controllers/mpc.py, model in controllers/mpc_model.py):
# single-track Pacejka model in Frenet coordinates along the raceline, RK4, CasADi + IPOPT,
# tracking the raceline and its planned speed profile, soft track-boundary constraints.
# A reference controller only: not a residual base (pipeline/factory.py refuses mode=residual).
name: mpc
horizon: 20              # N steps ...
dt: 0.05                 # ... of dt seconds: 1 s look-ahead
substeps: 2              # RK4 steps per MPC step
# stage cost l = w_n n^2 + w_phi phi_ref^2 + w_v (v_x - speed_scale v_race(s))^2, terminal w_terminal * l
w_n: 5.0
w_phi: 1.0
w_v: 1.0
w_terminal: 10.0
w_da: 0.01               # input-rate penalties (per step)
w_ddelta: 5.0
w_slack_l1: 100.0        # soft boundary constraints: L1 + L2 penalty on the slack [m]
w_slack_l2: 1000.0
speed_scale: 1.0         # reference = speed_scale * the raceline's planned speed (capped at v_max)
boundary_margin: null    # m kept from the boundaries; null: half the car's width
speed_lead_time: null    # s, speed command = v_x + a_0 * lead; null: 1 / speed_kp (the P loop's time constant)
delay_compensation: 0.0  # s: predict the estimate this far ahead (actuation delay) before solving
# IPOPT
max_iter: 30
tol: 1.0e-4
acceptable_tol: 1.0e-2
warm_start_duals: true
retry_cold: true         # after a failed warm start, one cold start in the same tick
