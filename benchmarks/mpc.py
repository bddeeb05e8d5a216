"""MPC solve time on one core: drive a few laps with the configured MPC (``conf/controller/mpc.yaml``)
and report the distribution of the wall time per solve (one solve per 40 Hz tick).

    python -m benchmarks.mpc [--json] [--track c_track] [--tires turbo] [--laps 3] [--cpu 0]

The process pins itself to one core (``--cpu``, default the first allowed one; ``--cpu -1`` leaves
the affinity alone) and limits BLAS threads to one. The simulator waits for the controller, so
solve times do not change lap times; on a real car the solve has to fit into the 25 ms tick.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import time
from pathlib import Path

import numpy as np
import yaml

CONF = Path(__file__).resolve().parents[1] / "conf" / "controller" / "mpc.yaml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--track", default="c_track")
    ap.add_argument("--tires", default="turbo")
    ap.add_argument("--laps", type=int, default=3, help="laps to drive (the first from standstill)")
    ap.add_argument("--cpu", type=int, default=None, help="core to pin to (default: the first allowed; -1: no pinning)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    if args.cpu != -1 and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu if args.cpu is not None else min(os.sched_getaffinity(0))})

    from controllers.mpc import build_mpc
    from envs.sim import SimCar, SimEffects, VehicleParams, load_tires
    from envs.tracks import load_track
    from pipeline.runs.protocol import drive

    tires = load_tires(args.tires)
    track = load_track(args.track, tires=tires)
    vehicle = VehicleParams()
    cfg = yaml.safe_load(CONF.read_text())
    t0 = time.perf_counter()
    ctrl = build_mpc(cfg, track, vehicle, tires.name)
    build_s = time.perf_counter() - t0
    car = SimCar(track, vehicle, tires, SimEffects(), lidar=None, seed=args.seed)
    t0 = time.perf_counter()
    trace = drive(car, ctrl, track, until=lambda laps: len(laps) >= args.laps, max_time=30.0 * args.laps)
    wall = time.perf_counter() - t0
    st = ctrl.stats
    ms = 1e3 * np.asarray(st.times)
    it = np.asarray(st.iterations)
    result = {
        "track": track.name, "tires": tires.name, "horizon": ctrl.p.horizon, "dt": ctrl.p.dt,
        "affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "build_s": round(build_s, 3), "wall_s": round(wall, 2),
        "laps": [{"time": round(lap.time, 3), "violations": int(lap.violations), "standing_start": bool(lap.standing_start)}
                 for lap in trace.laps],
        "solves": st.solves, "failures": st.failures, "statuses": st.statuses,
        "solve_ms": {k: round(float(v), 2) for k, v in (
            ("mean", ms.mean()), ("median", np.median(ms)), ("p90", np.percentile(ms, 90)),
            ("p99", np.percentile(ms, 99)), ("max", ms.max()))},
        "over_25ms": int(np.sum(ms > 25.0)),
        "iterations": {"mean": round(float(it.mean()), 2), "max": int(it.max())} if len(it) else None,
    }
    if args.json:
        print(json.dumps(result))
        return
    print(f"MPC N={ctrl.p.horizon} dt={ctrl.p.dt} on {track.name}/{tires.name}, cores {result['affinity']}, "
          f"NLP built in {build_s:.2f} s")
    print("laps: " + ", ".join(f"{lap['time']:.3f} s" + (" (standing)" if lap["standing_start"] else "")
                               + (f" [{lap['violations']} viol.]" if lap["violations"] else "") for lap in result["laps"]))
    s = result["solve_ms"]
    print(f"solves {st.solves}: median {s['median']:.1f} ms, p90 {s['p90']:.1f}, p99 {s['p99']:.1f}, "
          f"max {s['max']:.1f} (mean {s['mean']:.1f}); over the 25 ms tick: {result['over_25ms']}")
    if result["iterations"]:
        print(f"IPOPT iterations: mean {result['iterations']['mean']}, max {result['iterations']['max']}; "
              f"failures {st.failures} {st.statuses}")


if __name__ == "__main__":
    main()
