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
    """Publishes odometry at ``rate_hz`` (a car driving straight at 1 m/s) until paused; NaN on request.

    Faults to inject: ``frame`` (the odometry's ``header.frame_id``), ``stamp_offset`` [s] added to
    every stamp (negative: the stamps jump back), ``nan``, ``paused``. With ``scan_frame``, a small
    LaserScan in that frame goes out with every odometry message (``scan_frame`` may be changed later).
    """

    def __init__(self, domain_id: int, topic: str = "/car_state/odom", rate_hz: float = 50.0,
                 scan_frame: str | None = None, scan_topic: str = "/scan"):
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import LaserScan

        from envs.ros.config import qos_profile
        from envs.ros.runtime import NodeThread

        self.paused = False
        self.nan = False
        self.frame = "map"
        self.stamp_offset = 0.0
        self.scan_frame = scan_frame
        self.last_publish = 0.0
        self._ros = NodeThread("fake_estimator", domain_id=domain_id)
        reliable = qos_profile({"reliability": "reliable", "depth": 10})
        self._pub = self._ros.node.create_publisher(Odometry, topic, reliable)
        self._scan_pub = self._ros.node.create_publisher(LaserScan, scan_topic, reliable) if scan_frame else None
        self._ros.node.create_timer(1.0 / rate_hz, self._tick)

    def _tick(self) -> None:
        import numpy as np

        from envs.car import CarState, Scan
        from envs.ros.messages import scan_to_msg, state_to_odom

        if self.paused:
            return
        t = self._ros.seconds() + self.stamp_offset
        x = math.nan if self.nan else 0.0
        self._pub.publish(state_to_odom(CarState(t, x, 0.0, 0.0, 1.0, 0.0, 0.0), t, self.frame, "base_link"))
        if self._scan_pub is not None:
            scan = Scan(t, np.full(8, 5.0), -math.pi / 2, math.pi / 7)
            self._scan_pub.publish(scan_to_msg(scan, t, self.scan_frame, 0.1, 10.0, 50.0))
        self.last_publish = time.monotonic()

    def close(self) -> None:
        self._ros.close()
