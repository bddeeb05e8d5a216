"""The ROS side without rclpy: config validation, the missing-extra error, the CMake repointing, and
the RL env's handling of a car fault (truncation, waiting for the car), with a simulated car that faults."""
from __future__ import annotations

import csv
import sys

import numpy as np
import pytest

from envs.car import CarFault
from envs.ros.build import repoint_exports
from envs.ros.config import RosConfig
from envs.sim import SimCar


def test_defaults_match_common_f1tenth_stacks():
    cfg = RosConfig.from_mapping({"stale_odom_s": 0.05, "topics": {"odom": "/ego_racecar/odom"}})
    assert (cfg.topics.odom, cfg.topics.scan, cfg.topics.drive) == ("/ego_racecar/odom", "/scan", "/drive")
    assert cfg.qos["scan"] == "sensor_data" and cfg.qos["drive"]["reliability"] == "reliable"
    assert cfg.stale_odom_s == 0.05


@pytest.mark.parametrize("bad, message", [
    ({"stale_odom": 0.1}, "unknown ros config keys"),
    ({"topics": {"cmd": "/x"}}, "unknown ros.topics keys"),
    ({"qos": {"scan": "fast"}}, "unknown preset"),
    ({"qos": {"odom": {"reliability": "sometimes"}}}, "is not one of"),
    ({"qos": {"drive": {"depth": 0}}}, "positive integer"),
    ({"twist_frame": "odom"}, "twist_frame"),
    ({"stale_odom_s": 0.0}, "must be positive"),
])
def test_bad_config_is_a_clear_error(bad, message):
    with pytest.raises(ValueError, match=message):
        RosConfig.from_mapping(bad)


def test_env_ros_without_the_extra_says_how_to_install_it(monkeypatch, c_track, turbo):
    from envs.ros.runtime import RosUnavailable
    from envs.world import make_car

    monkeypatch.setitem(sys.modules, "ackermann_msgs", None)  # as if the package were not installed
    monkeypatch.setitem(sys.modules, "ackermann_msgs.msg", None)
    with pytest.raises(RosUnavailable, match="scripts/setup_ros.sh"):
        make_car({"name": "ros"}, c_track, turbo)


def test_unknown_env_is_a_clear_error(c_track, turbo):
    from envs.world import make_car

    with pytest.raises(ValueError, match="use env=sim or env=ros"):
        make_car({"name": "gazebo"}, c_track, turbo)


def test_repoint_exports_rewrites_only_missing_include_paths(tmp_path):
    cmake = tmp_path / "share" / "std_msgs" / "cmake"
    cmake.mkdir(parents=True)
    f = cmake / "export_std_msgs__rosidl_generator_pyExport.cmake"
    f.write_text('INTERFACE_INCLUDE_DIRECTORIES "/opt/python/cp311-cp311/include/python3.11;'
                 '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"\n')
    existing = tmp_path / "py" / "include" / "python3.11"
    existing.mkdir(parents=True)
    kept = cmake / "other.cmake"
    kept.write_text(f'set(X "{existing}")\n')  # a path that exists here is left alone
    changed = repoint_exports(tmp_path / "share", "/venv/include/python3.11", "/venv/numpy/_core/include")
    assert changed == [f]
    assert f.read_text() == 'INTERFACE_INCLUDE_DIRECTORIES "/venv/include/python3.11;/venv/numpy/_core/include"\n'
    assert kept.read_text() == f'set(X "{existing}")\n'


class FaultyCar(SimCar):
    """A simulated car whose state estimate goes stale once, at ``fail_at``."""

    fail_at: float | None = None
    ready_calls = 0

    def state(self):
        if self.fail_at is not None and self.now() >= self.fail_at:
            self.fail_at = None
            self.stop()
            raise CarFault("odometry is 150 ms old")
        return super().state()

    def wait_ready(self) -> None:
        self.ready_calls += 1


class Gate:
    stopped = False

    def acting_step(self) -> int:
        return 1

    def request_stop(self) -> None:
        self.stopped = True


def test_a_car_fault_truncates_the_episode_and_reset_waits_for_the_car(c_track, tmp_path):
    from controllers.pure_pursuit import PurePursuit
    from rl_env.env import EventLog, RacingEnv
    from rl_env.factory import default_config, make_rl_config

    car = FaultyCar(c_track, lidar=None)
    pp = PurePursuit(c_track.raceline)
    gate = Gate()
    rl = make_rl_config(default_config()["rl"])
    env = RacingEnv(car, c_track, pp, pp, rl, events=EventLog(tmp_path / "events.csv"), gate=gate)
    env.reset()
    zero = np.zeros(2, np.float32)
    for _ in range(3):
        assert not env.step(zero)[3]
    car.fail_at = car.now() + 0.05
    _, reward, terminated, truncated, info = env.step(zero)
    assert truncated and not terminated and info["car_fault"] and np.isfinite(reward)
    assert not gate.stopped  # a fault ends the episode, not the run
    assert car.ready_calls == 0
    env.reset()
    assert car.ready_calls == 1
    _, _, terminated, truncated, info = env.step(zero)
    assert not truncated and not info["car_fault"]
    assert [r["event"] for r in csv.DictReader(open(tmp_path / "events.csv"))] == ["fault"]
