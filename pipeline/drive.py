"""Drive the track with a base controller and print lap times.

    python -m pipeline.drive controller=pp track=c_track tires=turbo laps=5
"""
from __future__ import annotations

import csv
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from pipeline.runs.errors import INPUT_ERRORS, input_error, remove_unused_run_dir
from rl_env.factory import make_world


@hydra.main(config_path="../conf", config_name="drive", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        world = make_world(cfg, seed=cfg.seed)
    except INPUT_ERRORS as e:
        remove_unused_run_dir(run_dir)
        input_error(e, "pipeline.drive")
    from pipeline.runs.protocol import drive  # torch and matplotlib: imported once the input has passed its checks

    tires, track, car, controller = world.tires, world.track, world.car, world.controller
    trace = drive(car, controller, track, until=lambda laps: len(laps) >= cfg.laps, max_time=cfg.max_time)
    with open(run_dir / "laps.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["lap", "lap_time", "clean", "violations", "max_speed", "standing_start"])
        for lap in trace.laps:
            w.writerow([lap.index, f"{lap.time:.3f}", lap.clean, lap.violations, f"{lap.max_speed:.2f}", lap.standing_start])
    print(f"{cfg.controller.name} on {track.name} ({tires.name} tires), raceline {track.length:.2f} m")
    for lap in trace.laps:
        kind = "standing start" if lap.standing_start else "flying"
        print(f"  lap {lap.index + 1}: {lap.time:6.2f} s  {'clean' if lap.clean else f'{lap.violations} violation(s)'}"
              f"  max {lap.max_speed:.2f} m/s  ({kind})")
    if len(trace.laps) < cfg.laps:
        print(f"  stopped after {cfg.max_time:.0f} s of driving with {len(trace.laps)} of {cfg.laps} laps")
    print(f"run directory: {run_dir}")


if __name__ == "__main__":
    main()
