# @package _global_
# Issue #16: the pretrained generalist (pretrained/map_turbo.pt) deployed zero-shot on the 7 held-out tracks
# (conf/heldout/: the C- and Y-track, 5 generated circuits of 60-450 m) with both tire sets, beside its base
# controller: three arms (conf/zero_shot/), each one pipeline.evaluate run through the paper's protocol.
#   python -m pipeline.evaluate -m +experiment=generalist_zero_shot [checkpoint=<your .pt or run dir>]
#   python -m pipeline.report sweeps/generalist_zero_shot/<time>
defaults:
  - override /hydra/launcher: local

checkpoint: pretrained/map_turbo.pt

hydra:
  launcher:
    n_jobs: ${parallel_runs:1}   # a deployment keeps one core busy
  sweep:
    dir: sweeps/generalist_zero_shot/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:runtime.choices.heldout}_${tires.name}_${hydra:runtime.choices.zero_shot}
  sweeper:
    params:
      +heldout: c_track,y_track,gen_s4_60m,gen_s3_120m,gen_s11_250m,gen_s12_350m,gen_s13_450m
      tires: turbo,tpu
      +zero_shot: map,pretrained,pretrained_filter
