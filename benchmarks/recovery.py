"""Recovery robustness: random actions on the RL env, how long each recovery after a terminal takes
and how many time out (the simulator then puts the car back: a ``replaced`` event; a real car
would be stopped and the run would end).

    python -m benchmarks.recovery [--json] [--steps 6000] [--seeds 10 11 12] [overrides ...]
    python -m benchmarks.recovery controller=ftg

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
        replaced = sum(r["event"] == "replaced" for r in csv.DictReader(events.open()))
    return {"seed": seed, "recoveries": len(durations), "timed_out": replaced, "durations_s": durations}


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
           "over_10_s": int((d > 10.0).sum())}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{' '.join(args.overrides) or 'defaults'}: {out['recoveries']} recoveries in "
              f"{len(args.seeds)} x {args.steps} random-action steps, {out['timed_out']} timed out; "
              f"median {out['median_s']:.1f} s, p99 {out['p99_s']:.1f} s, max {out['max_s']:.1f} s")


if __name__ == "__main__":
    main()
