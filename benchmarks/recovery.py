"""Recovery robustness: random actions on the RL env, how long each recovery after a terminal takes,
how many time out (the simulator then puts the car back: a ``replaced`` event; a real car
would be stopped and the run would end) and how many leave the track themselves (``recovery_violation``
events: a crash on a real car).

    python -m benchmarks.recovery [--json] [--steps 6000] [--seeds 10 11 12] [overrides ...]
    python -m benchmarks.recovery controller=ftg
    python -m benchmarks.recovery track=generated track.seed=21 track.length=200
    python -m benchmarks.recovery rl.recovery_yaw_gain=0 rl.recovery_brake_step=1000   # the recovery before 292239d

Uniform random actions in [-1, 1]^2 leave the track far more often than a learning policy, so
this is a stress test of the state machine and its recovery controller, not a training statistic.
"""
from __future__ import annotations

import argparse
import csv
import json
import tempfile
from pathlib import Path

import numpy as np


def run(overrides: list[str], seed: int, steps: int) -> dict:
    from hydra import compose, initialize_config_dir

    from rl_env.factory import CONF_DIR, make_rl_env

    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    with tempfile.TemporaryDirectory() as tmp:
        events = Path(tmp) / "events.csv"
        env = make_rl_env(cfg, seed=seed, events=events)
        rng = np.random.default_rng(seed)
        env.reset(seed=seed)
        durations = []
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(rng.uniform(-1.0, 1.0, 2))
            if terminated or truncated:
                t0 = env.car.now()
                env.reset()  # the recovery drives back (or times out and the car is put back)
                if terminated:
                    durations.append(env.car.now() - t0)
        rows = list(csv.DictReader(events.open()))
    # a recovery follows each terminal (violation, heading-filter stop); it left the track if a recovery_violation
    # row comes before the next terminal
    left, exits, crashed = 0, 0, False
    for r in rows:
        if r["event"] in ("violation", "filter"):
            crashed = False
        elif r["event"] == "recovery_violation":
            exits += 1
            left += not crashed
            crashed = True
    return {"seed": seed, "recoveries": len(durations), "timed_out": sum(r["event"] == "replaced" for r in rows),
            "left_track": left, "exits": exits, "durations_s": durations}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of conf/train.yaml (controller=ftg, ...)")
    ap.add_argument("--steps", type=int, default=6000, help="RL steps per seed (10 Hz: 6000 = 10 min of driving)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[10, 11, 12])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    runs = [run(args.overrides, s, args.steps) for s in args.seeds]
    d = np.concatenate([r["durations_s"] for r in runs])
    out = {"overrides": args.overrides, "steps_per_seed": args.steps, "seeds": args.seeds,
           "recoveries": int(d.size), "timed_out": sum(r["timed_out"] for r in runs),
           "median_s": float(np.median(d)), "p99_s": float(np.percentile(d, 99)), "max_s": float(d.max()),
           "over_10_s": int((d > 10.0).sum()), "left_track": sum(r["left_track"] for r in runs),
           "exits": sum(r["exits"] for r in runs)}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{' '.join(args.overrides) or 'defaults'}: {out['recoveries']} recoveries in "
              f"{len(args.seeds)} x {args.steps} random-action steps, {out['timed_out']} timed out, "
              f"{out['left_track']} left the track ({out['exits']} exits); "
              f"median {out['median_s']:.1f} s, p99 {out['p99_s']:.1f} s, max {out['max_s']:.1f} s")


if __name__ == "__main__":
    main()
