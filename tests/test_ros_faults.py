"""Crash-proof runs on the ROS car, over real rclpy/DDS in the loopback-only namespace, against a fake
state estimator (and, end to end, the simulator node): a silent car (battery swap) is stopped, waited
for and driven again; NaN odometry, a wrong frame id and stamps jumping back are faults (a stop and a
``CarFault`` on the next step, never an exception in the executor thread), and good messages after
each of them make the car drivable again.

A real battery swap silences the car for 30-120 s; here silences are 3 s (with short timeouts): the
code path is the same, only the numbers differ.
"""
from __future__ import annotations

import csv
import dataclasses
import logging
import os
import signal
import threading
import time

import numpy as np
import pytest

from envs.car import CarFault
from tests.rosutil import DriveRecorder, FakeEstimator, ros, wait_until  # noqa: F401  (the ros fixture)

pytestmark = pytest.mark.slow

DOMAIN = 51
SILENCE_S = 3.0  # a real battery swap: 30-120 s
STALE_S = 0.3  # tolerant of a loaded 2-core machine; the stale limit itself is tested in test_ros_car.py


@pytest.fixture(scope="module")
def setup(ros):  # noqa: F811
    from envs.ros.car import RosCar
    from envs.ros.config import RosConfig
    from envs.sim import VehicleParams

    estimator = FakeEstimator(DOMAIN, scan_frame="laser")
    recorder = DriveRecorder(DOMAIN)
    cfg = RosConfig(domain_id=DOMAIN, wait_for_scan=True, wait_for_data_s=30.0, stale_odom_s=STALE_S,
                    reconnect_timeout_s=20.0, scan_frame="laser", clock_jump_tolerance_s=0.05)
    car = RosCar(cfg, VehicleParams())
    yield car, estimator, recorder
    car.close()
    recorder.close()
    estimator.close()


@pytest.fixture
def no_callback_errors(caplog):
    """No exception may escape into the executor thread (NodeThread logs those as 'callback ... failed')."""
    caplog.set_level(logging.INFO)
    yield caplog
    failed = [r.getMessage() for r in caplog.records if "callback of node" in r.getMessage()]
    assert not failed, failed


def _healthy(car, estimator):
    estimator.paused = estimator.nan = False
    estimator.frame, estimator.stamp_offset, estimator.scan_frame = "map", 0.0, "laser"
    car.wait_ready()


def _drive(car, seconds: float) -> None:
    for _ in range(int(seconds / 0.025)):
        car.send(0.1, 2.0)
        time.sleep(0.025)


def _drive_until_fault(car, timeout: float = 3.0) -> CarFault:
    """The control loop at 40 Hz until the car faults (CarFault from state() or send())."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        try:
            car.state()
            car.send(0.1, 2.0)
        except CarFault as e:
            return e
        time.sleep(0.025)
    raise AssertionError(f"no CarFault within {timeout:.0f} s")


def _drives_again(car, recorder):
    """After wait_ready(): commands go out again, and the car's state is good."""
    assert car.fault is None
    t0 = time.monotonic()
    _drive(car, 0.1)
    assert car.state().x == 0.0
    wait_until(lambda: any(c[2] == 2.0 for c in recorder.since(t0)), 2.0, "a drive command after the fault")


def test_silent_car_is_stopped_waited_for_and_drives_on(setup, no_callback_errors, monkeypatch):
    """A battery swap: odometry stops; the car is stopped at once, wait_ready() waits (logging) until
    odometry is back, and the same car drives on (no restart)."""
    import envs.ros.car as car_module

    car, estimator, recorder = setup
    monkeypatch.setattr(car_module, "WAIT_LOG_PERIOD_S", 1.0)
    _healthy(car, estimator)
    _drive(car, 0.2)
    silent_before = car.faults["silent"]
    estimator.paused = True
    t_pause = time.monotonic()
    assert "ms old" in str(_drive_until_fault(car))
    threading.Timer(SILENCE_S, lambda: setattr(estimator, "paused", False)).start()
    car.wait_ready()
    t_back = time.monotonic()
    assert SILENCE_S - 0.2 < t_back - t_pause < SILENCE_S + 3.0
    t_stop = recorder.first_stop_after(t_pause)
    assert t_stop is not None and t_stop - t_pause < STALE_S + 0.3, "no prompt stop once odometry went silent"
    during = [c for c in recorder.since(t_stop) if c[0] < t_back]
    assert during and all((s, v) == (0.0, 0.0) for _, s, v in during), during  # stopped for the whole silence
    assert car.faults["silent"] == silent_before + 1
    assert any("battery swap?" in r.getMessage() for r in no_callback_errors.records)
    _drives_again(car, recorder)


def test_silence_longer_than_the_reconnect_timeout_is_a_fault_naming_it(setup, no_callback_errors):
    car, estimator, recorder = setup
    _healthy(car, estimator)
    _drive(car, 0.1)
    cfg = car.cfg
    car.cfg = dataclasses.replace(cfg, reconnect_timeout_s=1.0)
    try:
        estimator.paused = True
        _drive_until_fault(car)
        t0 = time.monotonic()
        with pytest.raises(CarFault, match=r"silent for \d+ s .*reconnect_timeout_s=1.*pipeline.ros_run resume="):
            car.wait_ready()
        assert 0.9 < time.monotonic() - t0 < 3.0
    finally:
        car.cfg = cfg
        estimator.paused = False
    car.wait_ready()  # the car is back after all: the same car drives again
    _drives_again(car, recorder)


def test_a_halted_run_does_not_wait_for_a_silent_car(ros):  # noqa: F811
    """The run stopping (halt_when) while the car is silent: wait_ready() raises at once, no 300 s wait."""
    from envs.ros.car import RosCar
    from envs.ros.config import RosConfig

    domain = DOMAIN + 1
    estimator, recorder = FakeEstimator(domain), DriveRecorder(domain)
    try:
        car = RosCar(RosConfig(domain_id=domain, wait_for_scan=False, wait_for_data_s=30.0, stale_odom_s=STALE_S))
        try:
            stopping = []
            car.halt_when(lambda: "the run is stopping" if stopping else None)
            _drive(car, 0.1)
            estimator.paused = True
            _drive_until_fault(car)
            threading.Timer(0.5, lambda: stopping.append(1)).start()
            t0 = time.monotonic()
            with pytest.raises(CarFault, match="halted"):
                car.wait_ready()
            assert time.monotonic() - t0 < 2.0
        finally:
            car.close()
        last = recorder.commands[-1]
        assert (last[1], last[2]) == (0.0, 0.0)
    finally:
        recorder.close()
        estimator.close()


def _nan(est):
    est.nan = True


def _wrong_frame(est):
    est.frame = "odom"


def _wrong_scan_frame(est):
    est.scan_frame = "base_laser"


def _stamp_back(est):
    est.stamp_offset = -0.15  # back by more than the tolerance (50 ms), less than the stale limit


@pytest.mark.parametrize("inject, kind, message", [
    (_nan, "nan", "non-finite odometry"),
    (_wrong_frame, "frame", "in frame 'odom', expected 'map'"),
    (_wrong_scan_frame, "scan_frame", "scan on /scan in frame 'base_laser', expected 'laser'"),
    (_stamp_back, "clock", "jumped back by 0.1"),
], ids=["nan", "frame", "scan-frame", "stamp-back"])
def test_a_bad_message_stops_the_car_faults_and_good_ones_make_it_drivable(setup, no_callback_errors, inject, kind,
                                                                           message):
    car, estimator, recorder = setup
    _healthy(car, estimator)
    _drive(car, 0.1)
    before = car.faults[kind]
    t0 = time.monotonic()
    inject(estimator)
    fault = _drive_until_fault(car)
    assert message in str(fault)
    t_stop = wait_until(lambda: recorder.first_stop_after(t0), 2.0, "a stop after the bad message")
    assert t_stop - t0 < 0.5, f"stop {1e3 * (t_stop - t0):.0f} ms after the bad message"
    with pytest.raises(CarFault):  # the fault holds until wait_ready() saw good messages
        car.send(0.1, 2.0)
    assert car.faults[kind] == before + 1
    logged = [r for r in no_callback_errors.records if r.levelno == logging.ERROR and message in r.getMessage()]
    assert len(logged) == 1, [r.getMessage() for r in logged]  # logged once per occurrence
    if kind == "clock":  # the stamps go on from the jump, monotonic again: already good
        car.wait_ready()
    else:
        estimator.nan, estimator.frame, estimator.scan_frame = False, "map", "laser"
        car.wait_ready()
    _drives_again(car, recorder)


def test_any_frame_is_accepted_with_an_empty_map_frame():
    from envs.ros.config import RosConfig

    assert RosConfig.from_mapping({"map_frame": "", "reconnect_timeout_s": None}).reconnect_timeout_s is None
    with pytest.raises(ValueError, match="reconnect_timeout_s"):
        RosConfig.from_mapping({"reconnect_timeout_s": 0})


def test_racing_env_waits_through_a_silence_in_the_same_battery(ros, tmp_path):  # noqa: F811
    """End to end: the simulator node goes silent mid-episode (SIGUSR1) for a few seconds; the step ends
    truncated with a ``fault`` row, reset() waits for the car, and driving goes on in the same env (the
    same battery), without counting the silence as driving time."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from benchmarks.ros_roundtrip import start_sim_node, stop_sim_node
    from rl_env.factory import CONF_DIR, make_rl_env

    domain = DOMAIN + 2
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("ros_run", overrides=[f"env.ros.domain_id={domain}", "env.ros.wait_for_data_s=60",
                                            "env.ros.reconnect_timeout_s=30", f"env.ros.stale_odom_s={STALE_S}",
                                            "controller=pp"])
    cfg = OmegaConf.to_container(cfg, resolve=True)
    sim = start_sim_node(domain_id=domain)
    env = None
    try:
        env = make_rl_env(cfg, seed=0, events=tmp_path / "events.csv")
        env.reset()
        zero = np.zeros(2, np.float32)
        for _ in range(3):
            env.step(zero)
        driven = env.curricula.driven_s
        os.kill(sim.pid, signal.SIGUSR1)  # the sim node goes silent: a battery swap
        silent = True
        try:
            for _ in range(20):
                _, _, terminated, truncated, info = env.step(zero)
                if truncated:
                    break
            assert truncated and not terminated and info["car_fault"]
            threading.Timer(SILENCE_S, os.kill, (sim.pid, signal.SIGUSR1)).start()
            silent = False
            t0 = time.monotonic()
            env.reset()  # waits for the car
            assert time.monotonic() - t0 > SILENCE_S - 1.0
        finally:
            if silent:
                os.kill(sim.pid, signal.SIGUSR1)
        for _ in range(3):
            _, _, _, truncated, info = env.step(zero)
            assert not truncated and not info["car_fault"], info
        assert env.curricula.driven_s - driven < 2.0, "the silence was counted as driving time"
        events = [r["event"] for r in csv.DictReader(open(tmp_path / "events.csv"))]
        assert events.count("fault") == 1, events
    finally:
        if env is not None:
            env.car.close()
        stop_sim_node(sim)
