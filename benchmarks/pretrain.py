"""Pretraining throughput: env steps/s of the collector workers and updates/s of the learner.

    python -m benchmarks.pretrain [--seconds 120] [--workers 1 2] [--ray] [--json]

Each arm is a ``python -m pipeline.pretrain`` child process on a pool of ``--tracks`` generated circuits
(60-250 m), run for ``--seconds`` of wall time and stopped; its rates are the medians of the learner's
10-s windows (``learner/train_metrics.csv``) after the first ``--skip`` windows (process start, the
tracks' first builds):

- ``collect, W workers``: ``pretrain.utd=0.01``, so the learner hardly holds the workers back: what W
  simulator processes collect on this machine (the per-worker rate is what a cluster node adds);
- ``learn, 2 workers``: the shipped setting (``pretrain.utd=0.5``): the learner's update rate, which is
  the limit of pretraining here and on any cluster with one learner;
- ``--ray``: the collect arm over a local Ray instance (``pretrain.ray.address=local``; needs the
  [distributed] extra; run it inside ``scripts/netns.sh``: Ray binds to loopback only there).
"""
from __future__ import annotations

import argparse
import csv
import json
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def windows(metrics: Path, skip: int) -> tuple[list[float], list[float]]:
    """Env steps/s and updates/s of the learner's 10-s windows, the first ``skip`` dropped."""
    if not metrics.is_file():
        return [], []
    with open(metrics) as f:
        rows = [(float(r["time"]), int(r["env_steps"]), int(r["updates"])) for r in csv.DictReader(f)]
    pairs = list(zip(rows, rows[1:]))[skip:]
    return ([(b[1] - a[1]) / (b[0] - a[0]) for a, b in pairs if b[0] > a[0]],
            [(b[2] - a[2]) / (b[0] - a[0]) for a, b in pairs if b[0] > a[0]])


def arm(name: str, overrides: list[str], seconds: float, skip: int, tracks: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        command = [sys.executable, "-m", "pipeline.pretrain", "pretrain.env_steps=100000000",
                   f"pretrain.tracks.generated={tracks}", "pretrain.tracks.lengths=[60,250]", "sac.buffer_size=200000",
                   f"hydra.run.dir={run}", *overrides]
        proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(seconds)
        proc.send_signal(signal.SIGINT)  # Ctrl-C: the run checkpoints and stops its workers
        try:
            proc.wait(120)
        except subprocess.TimeoutExpired:
            proc.kill()
        steps, updates = windows(run / "learner" / "train_metrics.csv", skip)
    return {"arm": name, "overrides": overrides, "windows": len(steps),
            "env_steps_per_s": statistics.median(steps) if steps else None,
            "updates_per_s": statistics.median(updates) if updates else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=120.0, help="wall time of each arm")
    ap.add_argument("--skip", type=int, default=2, help="first 10-s windows left out")
    ap.add_argument("--tracks", type=int, default=4, help="generated circuits in the pool")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--ray", action="store_true", help="also the collect arm on a local Ray instance")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    arms = [(f"collect, {w} worker{'s' if w > 1 else ''}", [f"pretrain.workers={w}", "pretrain.utd=0.01"])
            for w in args.workers]
    arms.append(("learn, 2 workers", ["pretrain.workers=2"]))
    if args.ray:
        arms.append(("collect, 2 Ray workers", ["pretrain.workers=2", "pretrain.utd=0.01", "pretrain.ray.address=local",
                                                "pretrain.ray.num_cpus=3"]))
    results = [arm(name, o, args.seconds, args.skip, args.tracks) for name, o in arms]
    if args.json:
        print(json.dumps(results, indent=1))
        return
    print("| arm | env steps/s | updates/s | windows |\n|---|---|---|---|")
    for r in results:
        def cell(v):
            return "—" if v is None else f"{v:.0f}"
        print(f"| {r['arm']} | {cell(r['env_steps_per_s'])} | {cell(r['updates_per_s'])} | {r['windows']} |")


if __name__ == "__main__":
    main()
