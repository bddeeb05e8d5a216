# python -m pipeline.drive: drive laps with a base controller and print lap times.
defaults:
  - env: sim
  - track: c_track
  - tires: turbo
  - controller: map
  - _self_
seed: 0
laps: 5
max_time: 300.0   # s of simulated driving before giving up
hydra:
  run:
    dir: outputs/drive/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
