# Your own track: python -m pipeline.drive track=custom track.centerline=/path/centerline.csv [track.raceline=/path/raceline.csv]
# Any scale works (lab tracks of 30-50 m, 1:10 F1 circuits of 250-550 m). Without a raceline, one is generated.
name: custom
centerline: ???
raceline: null
raceline_margin: 0.3
planning_margin: 0.85
raceline_speeds: replan  # replan: the raceline file's speeds re-planned for the tires along its path; file: kept as given
