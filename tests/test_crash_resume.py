"""Crash-proof runs: SIGKILL of the main process, the acting process, the trainer or the whole process
group at a random moment of warm-up, training or deployment, then ``resume=<run dir>``: the run goes
on to the end of its plan, its interrupted battery to the same driving budget, with every transition
written before the kill; a second run on a directory in use is refused."""
from __future__ import annotations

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

from collectors.shared_state import RunDirLock

pytestmark = pytest.mark.slow

MINUTES = 0.15  # 90 RL steps of driving: a short battery, long enough for every kill point
RUN = ["controller=pp", f"minutes={MINUTES}", "baseline=false", "sac.warmup_frames=32", "sac.batch_size=32",
       "checkpoint_every_min=0.03", "deploy_cfg.clean_laps=1", "deploy_cfg.max_laps=1"]
HOLD_BACK = 9 + 2  # transitions the write transforms hold at any time (HDRA: N - 1, n-step: n - 1)
KINDS = ("main", "acting", "trainer", "group")
# kill points: (name, first env step, last env step) of the battery, or the deployment after it
POINTS = (("warm-up", 5, 28), ("training", 45, 75), ("end of battery", 80, 88), ("deployment", None, None))
SEED = 20261216


def cases() -> list[tuple[str, str, float]]:
    """The seeded matrix: every process kind at warm-up and in training, the main process and the whole
    group also at the end of the battery and during the deployment (no child processes run then)."""
    rng = random.Random(SEED)
    out = []
    for name, lo, hi in POINTS:
        for kind in KINDS:
            if name in ("end of battery", "deployment") and kind in ("acting", "trainer"):
                continue
            out.append((kind, name, rng.uniform(lo, hi) if lo is not None else rng.uniform(0.0, 1.5)))
    return out


def start(run_dir: Path, *overrides: str, deploy: bool = True) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "pipeline.train", *RUN, f"deploy={str(deploy).lower()}", *overrides,
                             f"hydra.run.dir={run_dir}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)


def env_steps(run_dir: Path) -> int:
    """The run's env step count, read from its shared control block (slot 0: collectors.shared_state)."""
    block = run_dir / "learner" / "control.bin"
    return int(np.fromfile(block, dtype=np.int64, count=1)[0]) if block.is_file() and block.stat().st_size else -1


def holder(pid: int, name: str) -> bool:
    """Whether process ``pid`` has a file called ``name`` open (the acting process: acting.log; the
    trainer: train_metrics.csv)."""
    try:
        return any(os.readlink(fd).endswith("/" + name) for fd in Path(f"/proc/{pid}/fd").iterdir())
    except OSError:
        return False


def victim(proc: subprocess.Popen, run_dir: Path, kind: str) -> int:
    if kind in ("main", "group"):
        return proc.pid
    name = "acting.log" if kind == "acting" else "train_metrics.csv"
    for _ in range(200):
        pids = [p for p in RunDirLock(run_dir).children_pids() if holder(p, name)]
        if pids:
            return pids[0]
        time.sleep(0.02)
    raise AssertionError(f"no {kind} process found")


def wait_for_point(proc: subprocess.Popen, run_dir: Path, point: str, at: float, timeout: float = 120.0) -> int:
    """Wait for the kill point; returns the env steps counted then."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        assert proc.poll() is None, f"the run ended before the kill point {point}: {proc.stdout.read()[-3000:]}"
        if point == "deployment":
            summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").is_file() else {}
            if summary.get("batteries") and summary.get("pending", [{}])[0].get("kind") == "deployment":
                time.sleep(at)
                return env_steps(run_dir)
        elif env_steps(run_dir) >= at:
            return env_steps(run_dir)
        time.sleep(0.005)
    raise AssertionError(f"kill point {point} not reached in {timeout:.0f} s")


def finish(proc: subprocess.Popen, timeout: float = 240.0) -> str:
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise AssertionError(f"the run hung: {proc.communicate()[0][-3000:]}") from None
    return out


@pytest.mark.parametrize("kind, point, at", cases(), ids=[f"{k}@{p}" for k, p, _ in cases()])
def test_a_killed_run_resumes_to_the_end_with_its_transitions(tmp_path, kind, point, at):
    run_dir = tmp_path / "run"
    deploy = point == "deployment"  # the other cases leave the deployment out: it is the same after any kill
    proc = start(run_dir, deploy=deploy)
    counted = wait_for_point(proc, run_dir, point, at)
    pid = victim(proc, run_dir, kind)
    if kind == "group":
        os.killpg(proc.pid, signal.SIGKILL)
    else:
        os.kill(pid, signal.SIGKILL)
    print(f"{kind} (pid {pid}) killed at {point}, env step {counted}")
    first = finish(proc)
    summary = json.loads((run_dir / "summary.json").read_text())
    if summary.get("status") != "done":  # killed (or failed): resume goes on with the rest of the plan
        deadline = time.monotonic() + 15.0
        while RunDirLock(run_dir).children_pids() and time.monotonic() < deadline:
            time.sleep(0.1)  # orphans of a killed main stop by themselves within seconds
        assert not RunDirLock(run_dir).children_pids(), "orphaned processes kept running"
        resumed = start(tmp_path / "hydra", f"resume={run_dir}", deploy=deploy)
        out = finish(resumed)
        assert resumed.returncode == 0, out[-4000:]
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["interruptions"] and summary["interruptions"][-1]["stage"]["kind"] in ("battery", "deployment")
        if point != "deployment":
            # every transition written before the kill is in the buffer the resumed battery started from
            learner = json.loads((run_dir / "learner" / "summary.json").read_text())
            assert learner["buffer_recovered"] >= counted - HOLD_BACK - 1, (learner, counted)
    else:
        assert kind == "trainer", first[-3000:]  # a dead trainer: the car drove on with the base controller
        assert summary["train"]["trainer_died"]
    assert summary["status"] == "done" and not summary["pending"] and "battery_in_progress" not in summary
    assert [b["number"] for b in summary["batteries"]] == [1]
    # the interrupted battery went on to its own budget, not a fresh full battery
    driven = json.loads((run_dir / "curricula.json").read_text())["driven_s"]
    assert 60 * MINUTES - 1 < driven < 60 * MINUTES + 8, driven
    if deploy:
        assert [d["label"] for d in summary["deployments"]] == ["1 battery"] and summary["policy"]["n_laps"] >= 1
    assert not RunDirLock(run_dir).children_pids()


def test_a_run_directory_in_use_is_refused_naming_the_live_pid(tmp_path):
    run_dir = tmp_path / "run"
    proc = start(run_dir, "minutes=2")
    try:
        wait_for_point(proc, run_dir, "training", 20)
        second = start(tmp_path / "hydra", f"resume={run_dir}")
        out = finish(second, timeout=120)
        assert second.returncode != 0 and f"in use by pid {proc.pid}" in out, out[-3000:]
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        finish(proc)
