"""The paper's deployment protocol (Section 4), in one place: the 40 Hz driving loop of a classical
controller, the deployment of a learned policy (deterministic actions at 15 Hz, the state machine
recovering after violations), the stop rule (20 violation-free flying laps or the cap), the metrics,
and the files a protocol run writes (``summary.json``, ``laps.csv``, ``best_lap.npz``, figures)."""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from controllers.base import Controller
from envs.car import Car
from envs.laps import Lap, lap_time_stats
from envs.monitor import RaceMonitor
from envs.tracks.track import Track
from pipeline.runs.figures import LapProfile, lap_profile, planned_profile, plot_deployment
from rl_env.env import RacingEnv


@dataclass
class Trace:
    """Per-tick log of a run (for figures) and the laps it completed."""

    laps: list[Lap] = field(default_factory=list)
    rows: list[tuple[float, float, float, float, float, float, bool, int]] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        """Columns t, x, y, v, s, d, inside, lap (index of the lap the tick belongs to)."""
        a = np.array(self.rows, dtype=float).reshape(-1, 8)
        return {k: a[:, i] for i, k in enumerate(("t", "x", "y", "v", "s", "d", "inside", "lap"))}


def drive(car: Car, controller: Controller, track: Track, until: Callable[[list[Lap]], bool], max_time: float,
          rate_hz: float = 40.0) -> Trace:
    """Drive until ``until(laps)`` is true or ``max_time`` of car time has passed."""
    controller.reset()
    monitor = RaceMonitor(car, track)
    trace = Trace()
    dt = 1.0 / rate_hz
    t_end = car.now() + max_time
    try:
        while car.now() < t_end:
            tick = monitor.update()
            st = tick.state
            trace.rows.append((st.t, st.x, st.y, st.v_x, tick.s, tick.d, tick.inside, len(trace.laps)))
            if tick.lap is not None:
                trace.laps.append(tick.lap)
                if until(trace.laps):
                    break
            car.send(*controller(st, car.scan()))
            car.advance_to(car.now() + dt)
    finally:
        car.stop()
    return trace


# --- stop rule and metrics --------------------------------------------------------------------------
def protocol_done(laps: list[Lap], clean_target: int, max_laps: int) -> bool:
    """Stop rule: ``clean_target`` clean flying laps, or ``max_laps`` flying laps in total."""
    flying = [lap for lap in laps if not lap.standing_start]
    return sum(lap.clean for lap in flying) >= clean_target or len(flying) >= max_laps


def deployment_metrics(laps: list[Lap], clean_target: int = 20) -> dict:
    """t_min, t_max, t_mean, sigma over the first ``clean_target`` clean flying laps; n_bound is the
    number of boundary violations up to the last of them, n_filter the heading-filter stops (each
    ends its lap as not clean), n_laps the flying laps driven until then.

    The standing-start lap is not a flying lap and is left out. ``sigma`` is the sample standard
    deviation. With fewer clean laps than the target the statistics cover those there are and
    ``complete`` is False: the run hit its lap cap.
    """
    flying = [lap for lap in laps if not lap.standing_start]
    clean_idx = [i for i, lap in enumerate(flying) if lap.clean][:clean_target]
    upto = flying[: clean_idx[-1] + 1] if len(clean_idx) == clean_target else flying
    times = [flying[i].time for i in clean_idx]
    return {**lap_time_stats(times), "n_bound": int(sum(lap.violations for lap in upto)),
            "n_filter": int(sum(lap.filter_stops for lap in upto)), "n_laps": len(upto),
            "laps_clean": len(times), "complete": len(times) == clean_target}


# --- the protocol runs ------------------------------------------------------------------------------
def run_protocol(car: Car, controller: Controller, track: Track, clean_laps: int = 20, max_laps: int = 60,
                 max_time: float = 3600.0) -> tuple[Trace, dict]:
    """A classical controller through the protocol; returns the per-tick trace and the metrics."""
    trace = drive(car, controller, track, until=lambda laps: protocol_done(laps, clean_laps, max_laps), max_time=max_time)
    return trace, deployment_metrics(trace.laps, clean_laps)


def deterministic_policy(actor: torch.nn.Module) -> Callable[[np.ndarray], np.ndarray]:
    """obs -> action with the actor's mode (tanh of the Gaussian mean), no exploration noise."""

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = actor(TensorDict({"observation": torch.as_tensor(obs, dtype=torch.float32)}, []))
        return td["action"].numpy()

    return act


def deploy_policy(env: RacingEnv, act: Callable[[np.ndarray], np.ndarray], clean_laps: int = 20, max_laps: int = 60,
                  max_time: float = 3600.0) -> tuple[Trace, dict]:
    """A learned policy through the protocol in ``env``; returns the per-tick trace and the metrics."""
    env.trace = []
    obs, _ = env.reset()
    t_end = env.car.now() + max_time
    try:
        while env.car.now() < t_end and not protocol_done(env.monitor.laps.laps, clean_laps, max_laps):
            obs, _, terminated, truncated, _ = env.step(act(obs))
            if terminated or truncated:
                obs, _ = env.reset()
    finally:
        env.car.stop()
    trace = Trace(laps=list(env.monitor.laps.laps), rows=env.trace)
    return trace, {**deployment_metrics(trace.laps, clean_laps), **safety_counts(env)}


def safety_counts(env: RacingEnv) -> dict:
    """The model filter's counts of a deployment (all 0 without it)."""
    f = env.safety
    return {"interventions": f.interventions if f else 0, "fallbacks": f.fallbacks if f else 0,
            "filter_timeouts": f.timeouts if f else 0}


# --- the files of a protocol run --------------------------------------------------------------------
def write_laps_csv(path: Path, trace: Trace) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["lap", "sim_time", "wall_time", "lap_time", "violation", "max_speed", "standing_start",
                    "filter_stops"])
        for lap in trace.laps:
            w.writerow([lap.index, f"{lap.t_end:.3f}", f"{lap.wall_end:.3f}", f"{lap.time:.4f}", int(lap.violations > 0),
                        f"{lap.max_speed:.3f}", int(lap.standing_start), lap.filter_stops])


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
