# safety=model: the heading filter plus the model-based predictive filter (rl_env/safety.py): each RL step the
# proposed residual (E2E: command) is held for one step and the fallback (the base with the slowest speed
# residual; E2E: the recovery controller braking to 3 m/s) predicted over `horizon` from the state estimate; the
# first scale of it that keeps the rear axle `margin` inside the track is applied, else the fallback.
name: model
horizon: 1.2        # s predicted (0.8 s let ~2x as many random residuals through: benchmarks/safety.py)
margin: 0.1         # m the rear axle keeps to both boundaries
scales: [1.0, 0.5, 0.25, 0.0]   # residual scales tried, in order (0: the base alone)
budget_ms: 5.0      # compute per RL step; past it the step falls back (counted as a timeout)
delay: 0.02         # s: the actuation delay the model assumes (the car's; the simulator's is env.effects.actuation_delay)
# The learning signal of an intervention. proposed: the transition stores the policy's action with `penalty` off
# its reward, so the critic learns that proposing an unsafe command pays less than proposing the safe one.
# executed: it stores the command the filter applied, and the policy never learns that its proposal was cut; it
# then leans on the filter (C-track, 3 seeds: ~2,000 interventions a battery, not ~300, and +3.8 % lap time
# against the heading filter instead of -1.0 %: docs/results_reading.md, `safety_learning_signal`).
action: proposed    # the action a transition stores: proposed (the policy's) | executed (what the car did)
penalty: 2.0        # subtracted from the reward of a non-terminal step the filter changed (a step's progress reward is ~8)
# heading: a safe prediction also keeps the heading filter's limit psi_filter, so that the filter, not the heading
# filter's stop and the recovery after it, turns the agent back (those recoveries were where E2E crashed). E2E (C-track,
# 3 seeds): every first-battery deployment clean with it, every one capped or with violations without it. RL-MAP,
# both settings in one sweep (3 seeds each): C-track -82 % violations at -2.5 % t_mu, 250 m circuit -78 % at -0.2 %
# (without it: +1.3 %). docs/results_reading.md, `safety_e2e_heading` and `safety_heading_default`.
heading: true       # true | false
heading_margin: 0.0 # rad the predicted heading error keeps inside psi_filter: the prediction and the heading filter's
# measurement (from the noisy estimate) differ by a few hundredths, so a prediction at the limit can still be stopped.
# 0.05 made the old pretrained checkpoint's (39a60fd) zero-shot deployments under the filter clean: C-track 55 heading-filter stops
# in 60 laps to 0, n_bound 0 on all 14 tracks and tires (docs/generalist.md); for the checkpoint shipped since,
# 0.1 with last_resort=longest (conf/zero_shot/pretrained_filter_longest_margin.yaml): clean and at or below MAP on
# all 14, three deployment seeds. In training it gains nothing (C-track,
# 3 seeds: 5.0 violations a battery against 4.0, t_mu 8.82 s against 8.70 s: `safety_heading_margin`), hence 0.
# hold: where every scaled proposal fails, try before the fallback the proposal's steering (scaled by each of scales)
# with the backup's braking, predicted held over the horizon: braking on the car's own line. The fallback itself
# steps the steering back to the base's, which at top speed far off the raceline asks for more grip than there is:
# a pretrained policy holding the car 0.9 m off the raceline at 10 m/s spun there every lap (450 m circuit, Turbo:
# 58 violations in 60 laps, capped; with hold 4, complete). On the short tracks of the same sweeps it moved 0-1
# violations to 1-2 (docs/generalist.md), so it stays off by default.
hold: false         # true | false
# last_resort: what drives where no candidate (scaled or held) is predicted safe. backup: the fallback (the base with the
# backup residual), unchecked. longest: the fallback is predicted too, and of it and the candidates the one that keeps
# the margin for the most ticks is applied (ties: the fallback) -- a checked fallback, residual mode only. It is
# the setting to deploy a pretrained policy under: the shipped checkpoint zero-shot on 14 tracks x tires at or below
# MAP on 14 and clean on 13 (backup: 13 and 12; the 450 m circuit's spin, above, is gone). With uniform random
# residuals it leaves more violations (benchmarks.safety, 3 x 1,500 steps: 2 of 146 against 0 with the heading limit,
# 11 against 7 without), so training keeps the fallback (docs/generalist.md).
last_resort: backup # backup | longest
