"""A training run directory as the main job writes it and the reports read it.

``pipeline.train`` rewrites ``summary.json`` after every stage (``status`` "running", then "done"),
so a run killed from outside still shows how far it got; a run that raised leaves ``failure.json``
(exception, message, traceback). Reports find run directories anywhere under a sweep directory
and classify them: done, failed (``failure.json``) or incomplete (neither done nor failed: killed,
or still running).
"""
from __future__ import annotations

import csv
import json
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import OmegaConf

from envs.laps import Lap

SUMMARY, FAILURE, CONFIG = "summary.json", "failure.json", "config.yaml"


def read_json(path: Path) -> dict | None:
    """A JSON file's content, or None when it is missing or cut short."""
    try:
        return json.loads(Path(path).read_text())
    except (FileNotFoundError, NotADirectoryError, json.JSONDecodeError):
        return None


def write_json(path: Path, data: dict) -> None:
    """Write atomically: a reader never sees half a file."""
    tmp = Path(path).with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str))
    tmp.replace(path)


def write_failure(run_dir: Path, exc: BaseException) -> Path:
    """Record why a run stopped: the report lists it; the sweep goes on with the other runs."""
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / FAILURE
    write_json(path, {"error": type(exc).__name__, "message": str(exc), "time": time.time(),
                      "traceback": "".join(traceback.format_exception(exc))})
    return path


def read_events(path: Path) -> list[dict]:
    """The rows of a run's ``events.csv`` (laps and violations during training)."""
    if not Path(path).is_file():
        return []
    with open(path) as f:
        return list(csv.DictReader(f))


def read_laps(path: Path) -> list[Lap]:
    """The laps of a deployment's ``laps.csv`` (a lap with violations counts as one violation; files from
    before the heading-filter column have no filter stops)."""
    with open(path) as f:
        return [Lap(index=int(r["lap"]), t_start=float(r["sim_time"]) - float(r["lap_time"]), t_end=float(r["sim_time"]),
                    wall_end=float(r["wall_time"]), violations=int(r["violation"]), max_speed=float(r["max_speed"]),
                    standing_start=r["standing_start"] == "1", filter_stops=int(r.get("filter_stops") or 0))
                for r in csv.DictReader(f)]


@dataclass
class Run:
    """One run directory: its config, summary and failure record, and the Hydra overrides that made it."""

    path: Path
    config: dict
    summary: dict = field(default_factory=dict)
    failure: dict | None = None
    overrides: list[str] = field(default_factory=list)

    @property
    def status(self) -> str:
        if self.failure is not None:
            return "failed"
        # runs written before the status field existed are done once they have a training summary
        done = self.summary.get("status", "done" if "train" in self.summary else None) == "done"
        return "done" if done else "incomplete"

    def events(self) -> list[dict]:
        return read_events(self.path / "events.csv")


def load_run(path: Path) -> Run:
    """Read a run directory; its config from ``config.yaml``, else from Hydra's ``.hydra/config.yaml``."""
    path = Path(path)
    cfg_file = path / CONFIG if (path / CONFIG).is_file() else path / ".hydra" / CONFIG
    config = OmegaConf.to_container(OmegaConf.load(cfg_file), resolve=True) if cfg_file.is_file() else {}
    overrides_file = path / ".hydra" / "overrides.yaml"
    overrides = list(OmegaConf.load(overrides_file)) if overrides_file.is_file() else []
    return Run(path, config, read_json(path / SUMMARY) or {}, read_json(path / FAILURE), overrides)


def find_runs(root: Path) -> list[Run]:
    """Every run directory under ``root`` (or ``root`` itself), see :func:`is_run_dir`; deployment
    subdirectories (their own summary.json, no config) are not runs."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root} is not a directory")
    dirs = [d for d in [root, *sorted(p for p in root.rglob("*") if p.is_dir())] if is_run_dir(d)]
    return [load_run(d) for d in dirs]


def is_run_dir(path: Path) -> bool:
    """A run directory has the run's config (written first thing) or a failure record; Hydra's bare
    output directory of a ``resume=`` call has neither (the resumed directory is the run)."""
    return path.name != ".hydra" and any((path / m).is_file() for m in (CONFIG, FAILURE))
