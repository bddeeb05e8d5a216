# MPC, the paper's reference controller (controllers/mpc.py, model in controllers/mpc_model.py):
# single-track Pacejka model in Frenet coordinates along the raceline, RK4, CasADi + IPOPT,
# tracking the raceline and its planned speed profile, soft track-boundary constraints.
# A reference controller only: not a residual base (pipeline/factory.py refuses mode=residual).
# Tuned like pipeline.tune (both built-in tracks, Turbo tires, 3 flying laps, clean at nominal and at
# -10 % grip; the winner re-checked on 2 more seeds x 6 laps): at speed_scale 1.0 the MPC tracks the
# plan almost exactly (C 9.88 s, Y 7.63 s, both clean); clean candidates: 1.03 -> 9.60/7.42 s,
# 1.05 -> 9.43/7.29, 1.08 -> 9.22/7.11, 1.10 with w_v 0.3 -> 9.09/7.06, 1.10 with w_v 0.1 -> 9.04/7.09,
# 1.12 with w_v 0.3 -> 9.03/7.01 (this file); rejected (violations at -10 % grip): 1.10 with w_v 1.0,
# w_n 20, w_ddelta 1 or delay_compensation 0.02; 1.12 with w_v 1.0; 1.15 with w_v 0.1 or 0.3.
name: mpc
horizon: 20              # N steps ...
dt: 0.05                 # ... of dt seconds: 1 s look-ahead
substeps: 2              # RK4 steps per MPC step
# stage cost l = w_n n^2 + w_phi phi_ref^2 + w_v (v_x - speed_scale v_race(s))^2, terminal w_terminal * l
w_n: 5.0
w_phi: 1.0
w_v: 0.3
w_terminal: 10.0
w_da: 0.01               # input-rate penalties (per step)
w_ddelta: 5.0
w_slack_l1: 100.0        # soft boundary constraints: L1 + L2 penalty on the slack [m]
w_slack_l2: 1000.0
speed_scale: 1.12        # reference = speed_scale * the raceline's planned speed (capped at v_max); tuned, see above
boundary_margin: null    # m kept from the boundaries; null: half the car's width
speed_lead_time: null    # s, speed command = v_x + a_0 * lead; null: 1 / speed_kp (the P loop's time constant)
delay_compensation: 0.0  # s: predict the estimate this far ahead (actuation delay) before solving
# IPOPT
max_iter: 30
tol: 1.0e-4
acceptable_tol: 1.0e-2
warm_start_duals: true
retry_cold: true         # after a failed warm start, one cold start in the same tick
