"""Crash-proof runs: SIGKILL of the main process, the acting process, the trainer or the whole process
group at random moments of warm-up, training and deployment, each followed by ``resume=<run dir>``:
the run goes on to the end of its plan, its interrupted battery to the same driving budget, with
every transition written before each kill; a second run on a directory in use is refused."""
from __future__ import annotations

import itertools
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from collectors.run_lock import RunDirLock

pytestmark = pytest.mark.slow

MINUTES = 1.0  # 600 RL steps of driving: one battery long enough for the whole chain of kills
RUN = ["controller=pp", f"minutes={MINUTES}", "baseline=false", "sac.warmup_frames=32", "sac.batch_size=32",
       "checkpoint_every_min=0.05", "deploy_cfg.clean_laps=1", "deploy_cfg.max_laps=1"]
HOLD_BACK = 9 + 3  # transitions the write transforms hold at any time (HDRA: N - 1, then n-step: n)
SEED = 20261216


def kill_plan(seed: int = SEED, full: bool = True) -> list[tuple[str, str, float]]:
    """The seeded chain of kills of one run: the main process, the acting process and the whole group
    in warm-up (the first steps after a start) and in training, in random order, with the trainer
    killed in the warm-up of one start (that start then drives on with the base controller until the
    next kill); then the trainer in training, the main process and the group at the end of the
    battery, and both again during the deployment (no child processes run then). Each entry: (process
    kind, kill point, steps after the start of the process group, or seconds left in the battery, or
    seconds into the deployment). ``full=False``: the suite's 6 of these 12 (below)."""
    rng = random.Random(seed)
    battery = [(kind, point, rng.uniform(*span)) for kind in ("main", "acting", "group")
               for point, span in (("warm-up", (2, 12)), ("training", (25, 45)))]
    rng.shuffle(battery)
    battery.insert(rng.randrange(len(battery)), ("trainer", "warm-up", rng.uniform(2, 12)))
    end = [("trainer", "training", rng.uniform(25, 45))] + [(kind, "end of battery", rng.uniform(5, 12))
                                                            for kind in ("main", "group")]
    deployment = [(kind, "deployment", rng.uniform(0.0, 0.8)) for kind in ("group", "main")]
    plan = battery + end + deployment
    if full:
        return plan
    # the suite's chain: each process kind killed once in the battery, covering the most kill points (warm-up,
    # training, end of battery; then the earliest), in the plan's order, and both deployment kills
    options = [[k for k in plan[:-2] if k[0] == kind] for kind in ("main", "acting", "group", "trainer")]
    kept = max(itertools.product(*options), key=lambda c: (len({k[1] for k in c}), -sum(map(plan.index, c))))
    return [k for k in plan if k in kept] + deployment


def start(run_dir: Path, *overrides: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "pipeline.train", *RUN, *overrides, f"hydra.run.dir={run_dir}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)


def victim(proc: subprocess.Popen, hydra_dir: Path, kind: str) -> int:
    """The pid to kill: the main process, or the acting process or the trainer, as the run logged them."""
    if kind in ("main", "group"):
        return proc.pid
    line = next(x for x in (hydra_dir / "train.log").read_text().splitlines() if "run_async: acting pid" in x)
    acting, trainer = line.split("acting pid [")[1].split("]")[0], line.split("trainer pid ")[1].split(",")[0]
    return int(acting if kind == "acting" else trainer)


def finish(proc: subprocess.Popen, timeout: float = 240.0) -> str:
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise AssertionError(f"the run hung: {proc.communicate()[0][-3000:]}") from None
    return out


def counters(run_dir: Path) -> tuple[int, int]:
    """(env steps, updates) from the run's shared control block (slots 0 and 1: collectors.shared_state)."""
    try:
        steps, updates = np.fromfile(run_dir / "learner" / "control.bin", dtype=np.int64, count=2)
        return int(steps), int(updates)
    except (OSError, ValueError):
        return -1, -1


def acting_started(hydra_dir: Path) -> bool:
    """Whether the start logged in ``hydra_dir`` has its acting and training processes running."""
    log = hydra_dir / "train.log"
    return log.is_file() and "run_async: acting pid" in log.read_text()


def read_summary(run_dir: Path) -> dict:
    try:
        return json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return {}


def deploying(run_dir: Path) -> bool:
    s = read_summary(run_dir)
    return bool(s.get("batteries")) and s.get("pending", [{}])[0].get("kind") == "deployment"


def budget_left_s(run_dir: Path) -> float:
    current = read_summary(run_dir).get("battery_in_progress")
    try:
        driven = json.loads((run_dir / "curricula.json").read_text())["driven_s"]
    except (OSError, ValueError):
        driven = 0.0
    return current["budget_s"] - driven if current else float("inf")


def reach(proc: subprocess.Popen, run_dir: Path, hydra_dir: Path, point: str, at: float,
          timeout: float = 120.0) -> tuple[bool, int | None]:
    """Wait for a kill point of the start logged in ``hydra_dir``; (False, ...) if the stage it belongs
    to (battery or deployment) ended first. Also returns the env step count this start began with."""
    t0, started = time.monotonic(), None
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            return False, started
        if point == "deployment":
            if deploying(run_dir):
                time.sleep(at)
                return proc.poll() is None and deploying(run_dir), started  # not done meanwhile
        elif deploying(run_dir):
            return False, started
        elif acting_started(hydra_dir):  # this start's control block is up
            steps, updates = counters(run_dir)
            started = steps if started is None else started
            if point == "end of battery" and budget_left_s(run_dir) < at:
                return True, started
            if point == "warm-up" and steps >= started + at:
                return True, started
            if point == "training" and steps >= started + at and updates > 0:
                return True, started
        time.sleep(0.005)
    raise AssertionError(f"kill point {point} not reached in {timeout:.0f} s")


def recovered_buffer(hydra_dir: Path, proc: subprocess.Popen, timeout: float = 90.0) -> int | None:
    """The transitions a resumed run's buffer starts with, from its log (None if it logged none:
    it resumed into the deployment)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        text = (hydra_dir / "train.log").read_text() if (hydra_dir / "train.log").is_file() else ""
        for line in text.splitlines():
            if "the buffer goes on in place with" in line:
                return int(line.split("in place with ")[1].split()[0])
        if proc.poll() is not None or "deployment" in text:
            return None
        time.sleep(0.05)
    raise AssertionError("the resumed run did not start its battery")


def test_a_run_killed_again_and_again_resumes_to_the_end_with_its_transitions(tmp_path, request):
    """One run, killed by SIGKILL again and again (the seeded plan: each process kind in the battery and
    the main process and the group in the deployment: 6 kills; with CRASH_CHAIN=full the soak's 12, each kind in
    warm-up and in training, the main process and the group at the end of the battery too), each time resumed: it
    ends done, its battery driven to the same budget, with every transition written before a kill in the buffer of
    the next start."""
    run_dir = tmp_path / "run"
    proc, hydra_dir, starts, kills, log = start(run_dir), run_dir, 1, [], [f"seed {SEED}"]
    request.node.user_properties.append(("fault_injection_log", log))  # listed in the terminal summary (conftest.py)
    in_buffer = 0  # transitions the buffer of the current start began with
    plan = kill_plan(full=os.environ.get("CRASH_CHAIN") == "full")
    for kind, point, at in plan:
        reached, started = reach(proc, run_dir, hydra_dir, point, at)
        if not reached:
            log.append(f"{kind:7s} at {point} {at:.1f}: not reached (its stage ended first)")
            continue
        pid = victim(proc, hydra_dir, kind)
        counted = counters(run_dir)[0]
        if kind == "group":
            os.killpg(proc.pid, signal.SIGKILL)
        else:
            os.kill(pid, signal.SIGKILL)
        kills.append((kind, point))
        log.append(f"{kind:7s} (pid {pid}) killed at {point} {at:.1f}, env step {counted}")
        if kind == "trainer":
            continue  # the car drives on with the base controller; the run goes on
        finish(proc)
        deadline = time.monotonic() + 15.0
        while RunDirLock(run_dir).children_pids() and time.monotonic() < deadline:
            time.sleep(0.1)  # orphans of a killed main stop by themselves within seconds
        assert not RunDirLock(run_dir).children_pids(), "orphaned processes kept running:\n" + "\n".join(log)
        hydra_dir = tmp_path / f"hydra{starts}"
        proc, starts = start(hydra_dir, f"resume={run_dir}"), starts + 1
        recovered = recovered_buffer(hydra_dir, proc)
        if recovered is not None:
            log.append(f"        resumed, the buffer starts with {recovered} transitions")
            if point != "deployment" and started is not None:
                # all but the held-back transitions of the killed start's steps are kept
                assert recovered >= in_buffer + (counted - started) - HOLD_BACK - 1, "\n".join(log)
            in_buffer = recovered
    out = finish(proc)
    summary = read_summary(run_dir)
    assert proc.returncode == 0 and summary["status"] == "done", out[-4000:] + "\n".join(log)
    assert len(kills) == len(plan), "\n".join(log)
    assert not summary["pending"] and "battery_in_progress" not in summary
    assert len(summary["interruptions"]) == sum(kind != "trainer" for kind, _ in kills), "\n".join(log)
    assert [b["number"] for b in summary["batteries"]] == [1]
    # the interrupted battery went on to its own budget each time, not a fresh full battery
    driven = json.loads((run_dir / "curricula.json").read_text())["driven_s"]
    assert 60 * MINUTES - 1 < driven < 60 * MINUTES + 8, (driven, log)
    assert [d["label"] for d in summary["deployments"]] == ["1 battery"] and summary["policy"]["n_laps"] >= 1
    assert not RunDirLock(run_dir).children_pids()


def test_a_run_directory_in_use_is_refused_naming_the_live_pid(tmp_path):
    run_dir = tmp_path / "run"
    proc = start(run_dir)
    try:
        assert reach(proc, run_dir, run_dir, "training", 20)
        second = start(tmp_path / "hydra", f"resume={run_dir}")
        out = finish(second, timeout=120)
        assert second.returncode != 0 and f"in use by pid {proc.pid}" in out, out[-3000:]
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        finish(proc)
