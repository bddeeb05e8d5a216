"""Grid-search a base controller's parameters for the fastest clean laps, as a team does before a race.

    python -m pipeline.tune --controller pp --grid speed_scale=0.8,0.85,0.9 lookahead_gain=0.4,0.5,0.6
    python -m pipeline.tune --controller pp --generated 0:250 1:60 5:450 --mu-scales 0.9 1.0 --grid ...

Each candidate drives ``--laps`` flying laps on every track (the built-in ``--tracks`` and the
generated circuits ``--generated seed:length``), seed and grip level (``--mu-scales``: the car's mu
times each scale, while the controller keeps its nominal model, the day-to-day grip variation a race
setup must survive); a candidate with any boundary violation is rejected, the rest are ranked by the
summed mean lap time at nominal grip.
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools

import numpy as np
import yaml

from controllers import make_controller
from envs.sim import SimCar, SimEffects, VehicleParams, load_tires
from envs.tracks import load_track
from envs.world import make_track
from pipeline.runs.protocol import drive
from rl_env.factory import CONF_DIR, generated_track


def _value(text: str):
    return yaml.safe_load(text)


def score(cfg: dict, tracks: list, tires, laps: int, seeds: list[int], mu_scales: list[float]) -> tuple[float, list[str]]:
    """Summed mean flying-lap time over the tracks (nominal grip, mean over seeds), inf if any lap
    at any grip level had a violation."""
    total, notes = 0.0, []
    vehicle = VehicleParams()
    for track in tracks:
        times, bad = [], 0
        for seed, scale in itertools.product(seeds, mu_scales):
            ctrl = make_controller(cfg, track, vehicle, tires.name)
            car = SimCar(track, vehicle, dataclasses.replace(tires, mu=tires.mu * scale), SimEffects(), seed=seed)
            # a lap at 2 m/s at worst: a candidate that crawls is cut off, not waited for
            trace = drive(car, ctrl, track, until=lambda done: len(done) >= laps + 1,
                          max_time=max(40.0, track.length / 2.0) * (laps + 1))
            flying = [lap for lap in trace.laps if not lap.standing_start]
            bad += sum(lap.violations for lap in flying) + (laps - len(flying))
            if scale == 1.0:
                times += [lap.time for lap in flying]
        mean = float(np.mean(times)) if times else float("inf")
        notes.append(f"{track.name} {mean:.3f}s" + (f" ({bad} viol.)" if bad else ""))
        total += mean if bad == 0 else float("inf")
    return total, notes


def generated(spec: str, tires, ap: argparse.ArgumentParser):
    """The generated circuit of ``seed:length``, with its raceline for ``tires`` (as ``track=generated``)."""
    try:
        return make_track(generated_track(spec), tires)
    except ValueError as e:
        ap.error(f"--generated {spec}: {e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--controller", required=True, help="name of conf/controller/<name>.yaml to start from")
    ap.add_argument("--grid", nargs="+", default=[], help="param=v1,v2,... (one or more)")
    ap.add_argument("--tracks", nargs="*", default=["c_track", "y_track"], help="built-in tracks")
    ap.add_argument("--generated", nargs="*", default=[], metavar="SEED:LENGTH",
                    help="generated circuits (envs/tracks/generate.py), e.g. 0:250 1:60")
    ap.add_argument("--tires", default="turbo")
    ap.add_argument("--laps", type=int, default=4)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--mu-scales", type=float, nargs="+", default=[1.0], help="grip levels to survive, e.g. 0.9 1.0")
    args = ap.parse_args()

    base = yaml.safe_load((CONF_DIR / "controller" / f"{args.controller}.yaml").read_text())
    axes = {}
    for item in args.grid:
        key, _, values = item.partition("=")
        if key not in base:
            raise SystemExit(f"unknown parameter {key!r} for {args.controller}; known: {', '.join(sorted(base))}")
        axes[key] = [_value(v) for v in values.split(",")]
    tires = load_tires(args.tires)
    tracks = [load_track(t, tires=tires) for t in args.tracks] + [generated(spec, tires, ap) for spec in args.generated]
    results = []
    for combo in itertools.product(*axes.values()):
        cfg = {**base, **dict(zip(axes, combo))}
        total, notes = score(cfg, tracks, tires, args.laps, args.seeds, args.mu_scales)
        results.append((total, dict(zip(axes, combo)), notes))
        print(f"{dict(zip(axes, combo))}: {'; '.join(notes)}", flush=True)
    results.sort(key=lambda r: r[0])
    print("\nbest clean candidates:")
    for total, params, notes in results[:5]:
        if np.isfinite(total):
            print(f"  {params}: {'; '.join(notes)}")
    if not np.isfinite(results[0][0]):
        print("  none: every candidate had boundary violations")


if __name__ == "__main__":
    main()
