# python -m pipeline.pretrain: a generalist residual policy pretrained in simulation, every episode on another
# track and car (rl_env.domains), with the networks, loss, updater and replay buffer of on-board training.
# Its checkpoint starts an on-board run (python -m pipeline.train init_from=<run>/learner/checkpoint.pt) or
# deploys zero-shot (python -m pipeline.evaluate policy=<checkpoint>).
defaults:
  - train    # the nominal car, tires, base controller, mode, safety, rl, sac and algo of on-board training
  - _self_

pretrain:
  env_steps: 1000000      # RL steps in all (at 10 Hz: ~28 h of driving)
  max_wall_min: null      # or stop after this many minutes of wall time (over resumes), whichever comes first
  utd: 0.5                # updates per env step: the simulator gives far more data than the learner can use
                          # (0: collect only: with init_from and export, the prior data of a checkpoint)
  workers: 2              # collector processes, each its own simulator
  frames_per_batch: 200   # per worker and batch: the learner updates and publishes weights after each batch
  episode_s: 60.0         # s of driving after which an episode ends and the next one draws a new domain
  checkpoint_every_steps: 50000
  export: null            # a path (e.g. pretrained/map_turbo.pt): the final networks without the optimizer,
                          # with <path without .pt>.provenance.json
  export_prior: 8192      # and a uniform sample of this many of the buffer's transitions as <path without .pt>.prior.pt
                          # (~4 MB: an on-board run's prior.data; 0: none)
  tracks:
    generated: 24         # generated circuits (envs/tracks/generate.py), seeds seed, seed + 1, ...
    seed: 1000            # far from the generated circuits the experiments evaluate on (seeds 11-13, 0-10)
    lengths: [30, 500]    # m, drawn per circuit
    spread: log           # log: log-uniform, as many short lab tracks as long circuits; or uniform (docs/generalist.md)
    width_scale: [0.7, 1.0]  # factor on each circuit's widths, drawn uniformly: down to a narrow lab track's 1.3 m
    corners: standard     # the generator's rule of the tightest turns: standard | tight (a lab track's; envs/tracks/generate.py),
                          # or a list, e.g. [standard, tight]: the generated circuits under each rule (twice the pool)
    builtin: []           # built-in tracks to train on too; none by default: c_track and y_track are held out
  randomise:              # uniform per episode; factors on the config's nominal car (rl_env/domains.py)
    mu_scale: [0.85, 1.15]
    tire_stiffness: [0.85, 1.15]
    actuation_delay: [0.01, 0.04]
    steer_time_constant: [0.04, 0.09]
    mass: [0.9, 1.1]
    noise: [0.5, 2.0]
  ray:
    address: null         # null: TorchRL's MultiAsyncCollector on this machine; "local": a Ray instance started
                          # here (loopback only); "auto" or "ray://host:10001": a Ray cluster (pip install -e .[distributed])
    num_cpus: null        # of a local Ray instance (null: all)

hydra:
  run:
    dir: pretrained/runs/${controller.name}_${tires.name}_s${seed}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
