# python -m pipeline.train: on-board residual SAC (the paper's method) on the configured car.
defaults:
  - _self_
  - env: sim
  - track: c_track
  - tires: turbo
  - controller: map
  - mode: residual
  - safety: heading  # none | heading (the paper's filter) | model (+ the predictive filter, rl_env/safety.py)
  - override hydra/launcher: local   # multirun (-m): joblib, as many runs at a time as the cores allow

seed: 0
minutes: 20.0          # training budget in minutes of driving (one 5000 mAh battery)
realtime: false        # true: the simulator runs on the wall clock, exactly the on-car timing
batteries: 1           # batteries of `minutes` each, in one process (the later ones resume the first), each followed by a deployment
transfer_track: null   # a built-in track (conf/track/): after the first battery, deploy there zero-shot, then drive the other batteries there (few-shot)
references: []         # reference controllers (conf/controller/) deployed with the protocol next to the base controller, e.g. [mpc]
init_from: null        # a trainer checkpoint (a run's learner/checkpoint.pt, or a pretrained one) whose actor, critics,
                       # targets and entropy coefficient a fresh run starts from; its optimizer and replay buffer start empty
prior:                 # transitions of a pretraining mixed into the first updates' batches (with init_from: the first
  data: null           # updates, from a near-empty buffer, keep the loaded policy's experience). A file of pipeline.pretrain
                       # (<pretrain.export without .pt>.prior.pt). Off by default: measured slower in the first 10 min of
                       # driving than without it (docs/generalist.md, "Prior data")
  fraction: 0.5        # share of each batch drawn from it at the first update (RLPD's symmetric sampling) ...
  updates: 9600        # ... falling linearly to none at this update (9600: the first 5 min of driving at algo.utd 3.2)
resume: null           # a run directory to continue for `batteries` more (counters, buffer, curricula, networks, optimizers)
checkpoint_every_min: 2.0   # of driving
deploy_at_min: []     # minutes of driving (from the run's start) at which the policy then driving is kept
                      # (learner/policy_<m>min.pt) and deployed after training (deploy_<m>min/): learning over driving time
deploy: true           # run the deployment protocol on the trained policy afterwards
baseline: true         # ... and on the base controller, for the comparison table

rl:                    # the environment side of the paper's hyperparameter table (envs/rl_env.py RLConfig)
  mode: residual
  rl_rate_hz: 10.0
  control_rate_hz: 40.0
  steer_residual: 0.15
  speed_residual: [-0.5, 2.0]
  e2e_steer: 0.42
  e2e_speed_min: 0.5
  e2e_alpha: [1.0, 7.0]
  e2e_alpha_step: 0.5
  e2e_clean_laps: 3
  n_points: 20         # J
  horizon: 6.0         # m
  progress_gain: 10.0  # lambda
  penalty: 10.0        # p
  psi_filter: [0.5235987755982988, 1.5707963267948966]   # [pi/6, pi/2]
  psi_filter_step: 0.05
  realign_heading: 0.2     # rad: a recovery hands back once the heading is this close to the raceline's ...
  realign_offset: 0.4      # m: ... and the car this close to it, inside the track
  recovery_speed_max: 3.0  # m/s: recoveries drive at most this fast ...
  recovery_brake_step: 0.5 # m/s: ... braking to it no harder than a command this far under the car's speed
  recovery_yaw_gain: 2.0   # yaw-rate feedback on the recovery's steering: catches the spin a braking turn starts
  max_recovery_time: 20.0  # s: then a simulated car is put back on the line, a real one stopped (run error)

recovery:              # drives back to the raceline after a terminal where the base cannot: E2E (no base) and
                       # FTG (reactive: it would drive a turned car the wrong way round); PP and MAP recover themselves
  name: pp
  speed_scale: 0.5

sac:                   # the learning side of the paper's hyperparameter table
  lr: 3.0e-3
  gamma: 0.96
  batch_size: 256
  buffer_size: 1000000
  hidden: [256, 256]
  activation: relu
  tau: 0.005
  alpha_init: 1.0
  target_entropy: auto
  warmup_frames: 256   # frames in the buffer before the first update
  critic_warmup_updates: 0  # the run's first N updates train the critics only, the actor and alpha stay as loaded:
                            # for init_from, critics that learn the new car's values before the actor follows them
  update: fast_bf16    # fast_bf16: the hand-written SAC update (bf16 matmuls); torchrl: SACLoss and autograd (losses/updater.py)
  compile: true        # fast_bf16 as one torch.compile graph (~1.7x; needs a C++ compiler, g++ or $CXX); false: eager

algo:
  async: true          # acting and training in separate processes (false: one loop, the ablation's "sync")
  n_step: 3            # multi-step TD (1 = plain TD)
  hdra: true
  hdra_steps: 10       # N
  utd: 3.2             # updates per env step in simulation (32 Hz training / 10 Hz acting)
  sync_every_steps: 10 # weight sync period in env steps in simulation (1 s at 10 Hz)
  sync_period_s: 1.0   # weight sync period on the wall clock (realtime / real car)
  update_rate_hz: 32.0 # training rate on the wall clock (realtime / real car)
  max_lead_steps: 20   # back-pressure: how far acting may run ahead of training (env steps)

deploy_cfg:
  rl_rate_hz: 15.0
  safety: null         # none | heading | model during the deployment; null: the same as training
  clean_laps: 20
  max_laps: 60
  max_time: 3600.0

logger: csv            # csv or tensorboard
hydra:
  run:
    dir: runs/${controller.name}_${track.name}_${tires.name}_s${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:               # multirun: one sweep directory, one run directory per job (conf/experiment/ name theirs)
    dir: sweeps/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${controller.name}_${track.name}_${tires.name}_s${seed}
  job:
    chdir: false
