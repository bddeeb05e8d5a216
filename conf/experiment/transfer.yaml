# @package _global_
# The paper's generalisation study (Fig. 5, Table 6): RL-MAP trained on the C-track (Turbo tires, one
# battery), deployed on the Y-track without further training (zero-shot), then one more battery on
# the Y-track and deployed again (few-shot); 3 seeds. Each run also deploys its C-track policy and
# MAP on both tracks.
#   python -m pipeline.train -m +experiment=transfer
#   python -m pipeline.report sweeps/transfer/<time>
defaults:
  - override /controller: map
  - override /track: c_track
  - override /tires: turbo

minutes: 20.3   # the paper's T: 21.0 min on the C-track (Table 5), 19.6 min few-shot (Table 6); one length per run, their mean
batteries: 2
transfer_track: y_track

hydra:
  sweep:
    dir: sweeps/transfer/${now:%Y-%m-%d_%H-%M-%S}
    subdir: map_c_track_to_${transfer_track}_s${seed}
  sweeper:
    params:
      seed: 0,1,2
