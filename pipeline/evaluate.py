"""The paper's deployment protocol: drive until 20 violation-free flying laps, report the metrics.

    python -m pipeline.evaluate controller=map track=c_track tires=turbo [reference=<run dir>]

Violations do not end the run: the controller drives back to the raceline and goes on; a run
that reaches ``max_laps`` flying laps without 20 clean ones ends with the verdict "capped".
Writes ``summary.json``, ``laps.csv``, ``best_lap.npz`` (a reference for other runs) and the
figures into the run directory (``hydra.run.dir=...`` chooses it).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from controllers.base import Controller
from envs.car import Car
from envs.tracks.track import Track
from pipeline.driving import Trace, drive
from pipeline.factory import make_car, make_controller, make_tires, make_track, make_vehicle
from pipeline.metrics import deployment_metrics, protocol_done
from pipeline.plots import LapProfile, lap_profile, planned_profile, plot_deployment


def run_protocol(car: Car, controller: Controller, track: Track, clean_laps: int = 20, max_laps: int = 60,
                 max_time: float = 3600.0) -> tuple[Trace, dict]:
    trace = drive(car, controller, track, until=lambda laps: protocol_done(laps, clean_laps, max_laps), max_time=max_time)
    return trace, deployment_metrics(trace.laps, clean_laps)


def write_laps_csv(path: Path, trace: Trace) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["lap", "sim_time", "wall_time", "lap_time", "violation", "max_speed", "standing_start"])
        for lap in trace.laps:
            w.writerow([lap.index, f"{lap.t_end:.3f}", f"{lap.wall_end:.3f}", f"{lap.time:.4f}", int(not lap.clean),
                        f"{lap.max_speed:.3f}", int(lap.standing_start)])


def write_run(run_dir: Path, trace: Trace, metrics: dict, track: Track, label: str,
              reference: LapProfile | None = None, extra: dict | None = None) -> dict:
    """Write the run directory's files; returns the summary written to summary.json."""
    run_dir.mkdir(parents=True, exist_ok=True)
    write_laps_csv(run_dir / "laps.csv", trace)
    summary = {**metrics, "verdict": "ok" if metrics["complete"] else "capped", **(extra or {})}
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    flying = [lap for lap in trace.laps if not lap.standing_start]
    clean = [lap for lap in flying if lap.clean]
    shown = clean or flying  # no clean lap: the figures still show what the car did, marked as such
    if shown:
        best = lap_profile(trace.arrays(), min(shown, key=lambda lap: lap.time), track.length, label)
        if clean:
            best.save(run_dir / "best_lap.npz")  # a reference for other runs: clean laps only
        plot_deployment(run_dir, track, best, reference or planned_profile(track), [lap.time for lap in shown], label,
                        clean=bool(clean))
    return summary


def format_table(rows: list[tuple[str, dict]], title: str = "") -> str:
    """Markdown table in the paper's layout (t_min, t_max, t_mu, sigma, n_bound, T)."""
    def f(v, nd=2):
        return "—" if v is None else f"{v:.{nd}f}"

    lines = [title] if title else []
    lines += ["| Ctrl. | t_min [s] | t_max [s] | t_μ [s] | σ [s] | n_bound | n_laps | T [min] | verdict |",
              "|---|---|---|---|---|---|---|---|---|"]
    for name, m in rows:
        lines.append(f"| {name} | {f(m['t_min'])} | {f(m['t_max'])} | {f(m['t_mean'])} | {f(m['sigma'], 3)} | "
                     f"{m['n_bound']} | {m['n_laps']} | {f(m.get('T_min'), 1)} | {m.get('verdict', '')} |")
    return "\n".join(lines)


def evaluate_config(cfg: DictConfig, run_dir: Path) -> dict:
    """Build everything from the config, run the protocol, write the run directory."""
    tires = make_tires(cfg.tires)
    track = make_track(cfg.track, tires)
    car = make_car(cfg.env, track, tires, seed=cfg.seed)
    controller = make_controller(cfg.controller, track, make_vehicle(cfg.env), tires)
    trace, metrics = run_protocol(car, controller, track, cfg.clean_laps, cfg.max_laps, cfg.max_time)
    reference = LapProfile.load(Path(cfg.reference) / "best_lap.npz") if cfg.reference else None
    label = cfg.controller.name.upper()
    extra = {"controller": cfg.controller.name, "track": track.name, "tires": tires.name, "seed": cfg.seed}
    return write_run(run_dir, trace, metrics, track, label, reference, extra)


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    summary = evaluate_config(cfg, run_dir)
    print(format_table([(summary["controller"].upper(), summary)],
                       f"{summary['track']}, {summary['tires']} tires ({cfg.clean_laps} clean laps wanted)"))
    if summary["verdict"] != "ok":
        print(f"capped: only {summary['laps_clean']} clean laps in {summary['n_laps']} flying laps")
    print(f"run directory: {run_dir}")


if __name__ == "__main__":
    main()
