# python -m pipeline.evaluate: the paper's deployment protocol for a controller.
defaults:
  - env: sim
  - track: c_track
  - tires: turbo
  - controller: map
  - safety: model   # the model filter's settings of a deployment under it: safety.<key>= changes one (with policy=)
  - _self_
seed: 0
clean_laps: 20      # violation-free flying laps to collect (the paper's protocol)
max_laps: 60        # cap on flying laps: a hopeless run ends with the verdict "capped"
max_time: 3600.0    # s of driving, a second cap
policy: null        # a training run directory (or its learner/checkpoint.pt): deploy its trained policy on this
                    # track, tires and car instead of `controller` (its own base, observation and safety settings)
deploy_safety: null # with policy=: none | heading | model for this deployment; null: the run's deploy_cfg.safety
reference: null     # run directory whose fastest clean lap is the time-delta reference; null = the raceline plan
hydra:
  run:
    dir: outputs/evaluate/${controller.name}_${track.name}_${tires.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
