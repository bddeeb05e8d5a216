"""``python -m pipeline.ros_run`` against the simulator bridge over real DDS: the learning loop records
transitions and laps; a killed trainer and a killed acting process each end with the car stopped."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from benchmarks.ros_roundtrip import start_sim_node, stop_sim_node
from tests.rosutil import DriveRecorder, ros, wait_until  # noqa: F401  (the ros fixture)

DOMAIN = 41

pytestmark = pytest.mark.slow  # starts training or ROS processes



@pytest.fixture(scope="module")
def bridge(ros):  # noqa: F811
    sim = start_sim_node(domain_id=DOMAIN)
    recorder = DriveRecorder(DOMAIN)
    yield sim, recorder
    recorder.close()
    stop_sim_node(sim)


def start_run(run_dir: Path, *overrides: str) -> subprocess.Popen:
    log = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline.ros_run", f"env.ros.domain_id={DOMAIN}", "env.ros.wait_for_data_s=60",
         "minutes=2", "baseline=false", "deploy=false", "sac.warmup_frames=64", "sac.batch_size=64",
         f"hydra.run.dir={run_dir}", *overrides], stdout=log, stderr=subprocess.STDOUT, text=True)
    proc.log = log  # type: ignore[attr-defined]
    return proc


def output(proc: subprocess.Popen, run_dir: Path | None = None) -> str:
    """The run's last output, and (with ``run_dir``) its events: what a failure report needs."""
    proc.log.seek(0)  # type: ignore[attr-defined]
    text = proc.log.read()[-4000:]  # type: ignore[attr-defined]
    events = run_dir / "events.csv" if run_dir else None
    if events and events.is_file():
        text += "\nevents.csv:\n" + "\n".join(events.read_text().splitlines()[-20:])
    return text


def workers(pid: int) -> tuple[int, int]:
    """(acting, trainer): the run's spawned children; the acting one has the middleware loaded."""
    kids = [int(c) for t in Path(f"/proc/{pid}/task").iterdir() for c in (t / "children").read_text().split()]
    spawned = [k for k in kids if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes()]
    acting = [k for k in spawned if "rmw_fastrtps" in Path(f"/proc/{k}/maps").read_text()]
    assert len(spawned) == 2 and len(acting) == 1, (spawned, acting)
    return acting[0], next(k for k in spawned if k != acting[0])


def laps(run_dir: Path) -> int:
    events = run_dir / "events.csv"
    return sum(r["event"] == "lap" for r in csv.DictReader(events.open())) if events.is_file() else 0


def updating(run_dir: Path) -> bool:
    metrics = run_dir / "learner" / "train_metrics.csv"
    return metrics.is_file() and len(metrics.read_text().splitlines()) > 1


def assert_stopped_after(recorder: DriveRecorder, t: float, limit: float) -> float:
    """Within ``limit`` of the kill at ``t`` the car's latest command is a stop (a car already
    stopped by a fault when the process died counts: nothing drives it again). Returns the receipt
    time of that stop."""
    time.sleep(max(0.0, t + limit + 0.1 - time.monotonic()))  # + in-flight commands sent before the kill
    by_limit = [c for c in recorder.since(0.0) if c[0] <= t + limit]
    stops = [c[0] for c in by_limit if c[1] == 0.0 and c[2] == 0.0]
    last_drive = max((c[0] for c in by_limit if not (c[1] == 0.0 and c[2] == 0.0)), default=-1.0)
    if not stops or stops[-1] < last_drive:
        deadline = time.monotonic() + 10.0
        while recorder.first_stop_after(last_drive) is None and time.monotonic() < deadline:
            time.sleep(0.05)
        later = recorder.first_stop_after(last_drive)
        when = "none within 10 s" if later is None else f"{1e3 * (later - t):.0f} ms after the kill"
        raise AssertionError(f"the car was not stopped {1e3 * limit:.0f} ms after the kill (first stop: {when}); "
                             f"commands (receipt time - kill, steer, speed): "
                             f"{[(round(c[0] - t, 3), c[1], c[2]) for c in recorder.since(t - 0.2)[:12]]}")
    return min(s for s in stops if s > last_drive)


@pytest.mark.alone  # the car's stop within 0.25-0.3 s of a kill
def test_training_records_laps_and_transitions_and_a_killed_trainer_stops_the_car(bridge, tmp_path):
    _, recorder = bridge
    run = start_run(tmp_path)
    try:
        wait_until(lambda: laps(tmp_path) >= 1 and updating(tmp_path) or run.poll() is not None, 150.0,
                   "a lap and SAC updates")
        assert run.poll() is None, output(run, tmp_path)
        _, trainer = workers(run.pid)
        t_kill = time.monotonic()
        os.kill(trainer, signal.SIGKILL)
        # the orchestrator's and the car's watchdog's 20 ms polls, plus a shared 2-core machine's scheduling
        t_stop = assert_stopped_after(recorder, t_kill, 0.25)
        assert run.wait(90) == 0, output(run, tmp_path)
    finally:
        run.kill()
    assert all((s, v) == (0.0, 0.0) for _, s, v in recorder.since(t_stop)), "the car drove on after the stop"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["train"]["trainer_died"] and summary["train"]["updates"] > 0
    learner = json.loads((tmp_path / "learner" / "summary.json").read_text())
    assert learner["buffer_len"] > 50 and learner["env_steps"] >= learner["buffer_len"]
    assert laps(tmp_path) >= 1
    acting_log = (tmp_path / "acting.log").read_text()  # the car's own safety messages are in the run directory
    assert "acting on RosCar" in acting_log and "halting the car: the training process died" in acting_log


@pytest.mark.alone  # the car's stop within 0.25-0.3 s of a kill
def test_a_killed_acting_process_leaves_a_stop_as_the_last_command(bridge, tmp_path):
    _, recorder = bridge
    run = start_run(tmp_path)
    try:
        t0 = time.monotonic()
        wait_until(lambda: sum(v > 0 for _, _, v in recorder.since(t0)) > 80 or run.poll() is not None, 150.0,
                   "two seconds of driving")
        assert run.poll() is None, output(run)
        acting, _ = workers(run.pid)
        t_kill = time.monotonic()
        os.kill(acting, signal.SIGKILL)
        try:
            # the supervisor's stop, on the orchestrator's 20 ms poll, plus a shared 2-core machine's
            # scheduling; not the guard's 400 ms timeout, whose node may not have discovered the
            # driving process's publisher yet
            assert_stopped_after(recorder, t_kill, 0.3)
        except AssertionError as e:
            raise AssertionError(f"{e}\nthe run's output:\n{output(run)}") from None
        code = run.wait(90)
    finally:
        run.kill()
    assert code != 0 and f"(signal {signal.SIGKILL.value}): stopping the car" in output(run), output(run)
    time.sleep(0.3)
    last = recorder.since(t_kill)[-1]
    assert (last[1], last[2]) == (0.0, 0.0)


@pytest.mark.alone  # 5 s of wall-clock driving at 40 Hz: beside another test it drove 79 of the >100 commands asked
def test_deploy_drives_a_checkpoint_and_ends_with_a_stop(bridge, tmp_path):
    import torch
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from losses.networks import make_actor_critic
    from rl_env.factory import CONF_DIR

    _, recorder = bridge
    trained = tmp_path / "trained"
    (trained / "learner").mkdir(parents=True)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        OmegaConf.save(compose("ros_run"), trained / "config.yaml")  # a training run's directory ...
    actor, _ = make_actor_critic(129, 2, (256, 256))
    torch.save({"actor": actor.state_dict()}, trained / "learner" / "checkpoint.pt")  # ... with its checkpoint
    out = tmp_path / "deploy_run"
    t0 = time.monotonic()
    run = start_run(out, "task=deploy", f"run_dir={trained}", "deploy_cfg.max_time=5", "deploy_cfg.clean_laps=1")
    try:
        assert run.wait(120) == 0, output(run)
    finally:
        run.kill()
    assert "deployment of" in output(run)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["checkpoint"] == str(trained / "learner" / "checkpoint.pt")
    assert (out / "deploy" / "summary.json").is_file() and (out / "deploy" / "laps.csv").is_file()
    driven = recorder.since(t0)
    assert sum(v > 0.5 for _, _, v in driven) > 100, "the policy did not drive the car"
    assert driven[-1][1:] == (0.0, 0.0)
