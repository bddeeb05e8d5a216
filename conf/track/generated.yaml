# A generated circuit (envs/tracks/generate.py: straights, hairpins, chicanes, sweepers, map-like noise), one override:
#   python -m pipeline.train track=generated track.seed=3 track.length=250
# Preview it: python -m envs.tracks.generate --seed 3 --length 250 --out /tmp/gen3
name: gen_s${.seed}_${.length}m   # the condition's name in run directories and tables
seed: 0
length: 250             # m, 30-500 (lab tracks to 1:10 F1 circuits)
width: null             # m, total width; null: varying 1.8-3.0 m along the track
width_scale: 1.0        # factor on the varying widths, 0.5-1.5 (0.7: 1.26-2.1 m, a narrow lab track)
corners: standard       # the rule of its tightest turns (envs/tracks/generate.py CORNERS): standard | tight (a lab track's)
noise: 0.02             # m, lateral noise of the centreline, as from a SLAM map
centerline: null        # generated
raceline: null          # null: generated for the tires; or a raceline file planned on this circuit
raceline_margin: 0.3    # m, generated raceline's distance to the boundaries
planning_margin: 0.85   # fraction of the tires' grip limit a generated or re-planned speed profile uses
raceline_speeds: replan # replan: a raceline file's speeds re-planned for the tires along its path; file: kept as given
