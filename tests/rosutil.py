"""Helpers of the ROS tests: the ``ros`` fixture (skip without the extra, refuse to start rclpy where
DDS traffic could leave loopback), a recorder of drive commands and a fake state estimator."""
from __future__ import annotations

import math
import os
import threading
import time

import pytest


@pytest.fixture(scope="session")
def ros():
    """Skip without the ROS extra; fail (never start rclpy) outside a loopback-only network namespace."""
    from envs.ros.runtime import RosUnavailable, check_private_network, require_ros

    try:
        require_ros()
    except RosUnavailable as e:
        pytest.skip(str(e))
    try:
        check_private_network()
    except RuntimeError as e:
        pytest.fail(f"{e}. Run the ROS tests as `bash scripts/netns.sh .venv/bin/python -m pytest ...`", pytrace=False)
    # rcl's log files of the tests' nodes go to the temp directory, not ~/.ros
    os.environ.setdefault("ROS_LOG_DIR", os.path.join(os.environ.get("TMPDIR", "/tmp"), "ros_test_logs"))


def wait_until(cond, timeout: float, what: str, poll: float = 0.01):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        value = cond()
        if value:
            return value
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


class DriveRecorder:
    """Records every AckermannDriveStamped on the drive topic: (receipt monotonic time, steer, speed)."""

    def __init__(self, domain_id: int, topic: str = "/drive"):
        from ackermann_msgs.msg import AckermannDriveStamped

        from envs.ros.config import qos_profile
        from envs.ros.runtime import NodeThread

        self.commands: list[tuple[float, float, float]] = []
        self._lock = threading.Lock()
        self._ros = NodeThread("drive_recorder", domain_id=domain_id)
        self._ros.node.create_subscription(AckermannDriveStamped, topic, self._on_drive,
                                           qos_profile({"reliability": "reliable", "depth": 100}))

    def _on_drive(self, msg) -> None:
        with self._lock:
            self.commands.append((time.monotonic(), msg.drive.steering_angle, msg.drive.speed))

    def since(self, t: float) -> list[tuple[float, float, float]]:
        with self._lock:
            return [c for c in self.commands if c[0] >= t]

    def first_stop_after(self, t: float) -> float | None:
        """Receipt time of the first stop command received after ``t``."""
        return next((c[0] for c in self.since(t) if c[1] == 0.0 and c[2] == 0.0), None)

    def close(self) -> None:
        self._ros.close()


class FakeEstimator:
    """Publishes odometry at ``rate_hz`` (a car driving straight at 1 m/s) until paused; NaN on request."""

    def __init__(self, domain_id: int, topic: str = "/car_state/odom", rate_hz: float = 50.0):
        from nav_msgs.msg import Odometry

        from envs.ros.config import qos_profile
        from envs.ros.runtime import NodeThread

        self.paused = False
        self.nan = False
        self.last_publish = 0.0
        self._ros = NodeThread("fake_estimator", domain_id=domain_id)
        self._pub = self._ros.node.create_publisher(Odometry, topic, qos_profile({"reliability": "reliable",
                                                                                   "depth": 10}))
        self._ros.node.create_timer(1.0 / rate_hz, self._tick)

    def _tick(self) -> None:
        from envs.car import CarState
        from envs.ros.messages import state_to_odom

        if self.paused:
            return
        t = self._ros.seconds()
        x = math.nan if self.nan else 0.0
        self._pub.publish(state_to_odom(CarState(t, x, 0.0, 0.0, 1.0, 0.0, 0.0), t, "map", "base_link"))
        self.last_publish = time.monotonic()

    def close(self) -> None:
        self._ros.close()
