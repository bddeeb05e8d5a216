"""The paper's deployment protocol: drive until 20 violation-free flying laps, report the metrics.

    python -m pipeline.evaluate controller=map track=c_track tires=turbo [reference=<run dir>]

Violations do not end the run: the controller drives back to the raceline and goes on; a run
that reaches ``max_laps`` flying laps without 20 clean ones ends with the verdict "capped".
Writes ``summary.json``, ``laps.csv``, ``best_lap.npz`` (a reference for other runs) and the
figures into the run directory (``hydra.run.dir=...`` chooses it).
"""
from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from pipeline.reporting.tables import format_table
from pipeline.runs.errors import INPUT_ERRORS, input_error, remove_unused_run_dir
from pipeline.runs.figures import LapProfile
from pipeline.runs.protocol import run_protocol, write_run
from rl_env.factory import make_world


def evaluate_config(cfg: DictConfig, run_dir: Path) -> dict:
    """Build everything from the config, run the protocol, write the run directory."""
    world = make_world(cfg, seed=cfg.seed)
    tires, track, car, controller = world.tires, world.track, world.car, world.controller
    trace, metrics = run_protocol(car, controller, track, cfg.clean_laps, cfg.max_laps, cfg.max_time)
    reference = LapProfile.load(Path(cfg.reference) / "best_lap.npz") if cfg.reference else None
    label = cfg.controller.name.upper()
    extra = {"controller": cfg.controller.name, "track": track.name, "tires": tires.name, "seed": cfg.seed}
    return write_run(run_dir, trace, metrics, track, label, reference, extra)


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        summary = evaluate_config(cfg, run_dir)
    except INPUT_ERRORS as e:
        remove_unused_run_dir(run_dir)
        input_error(e, "pipeline.evaluate")
    print(format_table([(summary["controller"].upper(), summary)],
                       f"{summary['track']}, {summary['tires']} tires ({cfg.clean_laps} clean laps wanted)"))
    if summary["verdict"] != "ok":
        print(f"capped: only {summary['laps_clean']} clean laps in {summary['n_laps']} flying laps")
    print(f"run directory: {run_dir}")


if __name__ == "__main__":
    main()
