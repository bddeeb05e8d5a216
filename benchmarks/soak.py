"""Soak: three batteries of one run, each killed (SIGKILL of the whole process group) part-way and
resumed; reports the peak memory (RSS) of the run's processes per battery, and what a killed run
leaves behind: processes, open files in the run directory, shared-memory files.

    python -m benchmarks.soak [--minutes 2] [--kill-at 0.5] [--json]

Each battery: ``pipeline.train`` (a fresh run, then ``resume=`` with ``batteries=1``) until
``--kill-at`` of its driving, SIGKILL of its group, then ``resume=`` to finish that battery. The
RSS is the sum over the main, acting and training processes, sampled every 0.2 s.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from collectors.run_lock import RunDirLock

RUN = ["controller=map", "deploy=false", "baseline=false"]


def tree(pid: int) -> list[int]:
    """``pid`` and its descendants (from /proc)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                todo += [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                continue
    return out


def rss_mib(pids: list[int]) -> float:
    total = 0
    for p in pids:
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            continue
    return total / 1024.0


def driven_s(run_dir: Path) -> float:
    try:
        return json.loads((run_dir / "curricula.json").read_text())["driven_s"]
    except (OSError, ValueError, KeyError):
        return 0.0


def drive(args: list[str], run_dir: Path, until_s: float | None, log: Path) -> tuple[float, int]:
    """Run ``pipeline.train`` until it ends, or SIGKILL its group once the run has driven ``until_s``;
    returns (peak RSS in MiB, exit code)."""
    with open(log, "a") as out:
        proc = subprocess.Popen([sys.executable, "-m", "pipeline.train", *args], stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
        peak = 0.0
        while proc.poll() is None:
            peak = max(peak, rss_mib(tree(proc.pid)))
            if until_s is not None and driven_s(run_dir) >= until_s:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                break
            time.sleep(0.2)
    return peak, proc.returncode


def shm() -> set[str]:
    return set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()


def open_files_under(root: Path) -> list[str]:
    """Files under ``root`` that any process still has open."""
    root_s, found = str(root), []
    for fd_dir in Path("/proc").glob("[0-9]*/fd"):
        try:
            found += [os.readlink(fd) for fd in fd_dir.iterdir() if os.readlink(fd).startswith(root_s)]
        except OSError:
            continue
    return found


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=2.0, help="driving per battery")
    ap.add_argument("--kill-at", type=float, default=0.5, help="fraction of a battery's driving at the kill")
    ap.add_argument("--batteries", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="soak_"))
    run_dir, log = root / "run", root / "train.log"
    shm_before = shm()
    rows = []
    t0 = time.time()
    for b in range(args.batteries):
        start = driven_s(run_dir)
        first = [*RUN, f"minutes={args.minutes}", f"hydra.run.dir={run_dir}"] if b == 0 else \
            [*RUN, f"resume={run_dir}", f"minutes={args.minutes}", "batteries=1", f"hydra.run.dir={root / f'h{b}a'}"]
        peak_a, _ = drive(first, run_dir, start + args.kill_at * 60.0 * args.minutes, log)
        peak_b, code = drive([*RUN, f"resume={run_dir}", f"hydra.run.dir={root / f'h{b}b'}"], run_dir, None, log)
        summary = json.loads((run_dir / "summary.json").read_text())
        rows.append({"battery": b + 1, "rss_before_kill_mib": peak_a, "rss_resumed_mib": peak_b, "exit": code,
                     "status": summary["status"], "driven_min": driven_s(run_dir) / 60.0,
                     "buffer_len": json.loads((run_dir / "learner" / "summary.json").read_text())["buffer_len"]})
    time.sleep(2.0)
    result = {"batteries": rows, "wall_s": time.time() - t0,
              "rss_growth": max(r["rss_resumed_mib"] for r in rows) / rows[0]["rss_resumed_mib"] - 1.0,
              "processes_left": RunDirLock(run_dir).children_pids(),
              "open_files_left": open_files_under(root), "shm_files_left": sorted(shm() - shm_before),
              "run_dir": str(run_dir), "command": " ".join(sys.argv)}
    if args.json:
        print(json.dumps(result, indent=1))
        return
    print("| battery | peak RSS before the kill [MiB] | peak RSS resumed [MiB] | status | driven [min] | buffer |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['battery']} | {r['rss_before_kill_mib']:.0f} | {r['rss_resumed_mib']:.0f} | {r['status']} | "
              f"{r['driven_min']:.2f} | {r['buffer_len']} |")
    print(f"RSS growth battery 1 -> {len(rows)}: {100 * result['rss_growth']:+.1f} %; processes left "
          f"{len(result['processes_left'])}, open files left {len(result['open_files_left'])}, shared-memory files "
          f"left {len(result['shm_files_left'])} {result['shm_files_left']}; {result['wall_s']:.0f} s wall")


if __name__ == "__main__":
    main()
