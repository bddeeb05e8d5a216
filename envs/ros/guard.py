"""A dead-man watchdog on the drive topic, for the process that supervises the driving process.

The car's own safety (``envs.ros.car``) lives in the process that drives; this guard covers that
process dying or hanging (SIGKILL, a stuck interpreter): it watches the commands on the drive topic
and publishes a stop when the last one was a non-stop command older than ``guard_timeout_s``
(longer than the car's own command timeout: this process can be starved too, and then sees a gap
that the driving process did not leave).
Closing it publishes a final stop, so after a run the last command on the topic is a stop.
:meth:`DriveGuard.stop_now` is for a supervisor that knows the driving process is gone (it does not
wait for the timeout, nor depend on this node having discovered the driving process's publisher).
"""
from __future__ import annotations

import logging
import threading

from envs.ros.config import RosConfig, qos_profile
from envs.ros.runtime import NodeThread, require_ros

log = logging.getLogger("envs.ros.guard")


class DriveGuard:
    """Stops the car when its commands stop coming; publishes a stop on close."""

    def __init__(self, cfg: RosConfig, name: str = "drive_guard", period_s: float = 0.02):
        require_ros()
        from ackermann_msgs.msg import AckermannDriveStamped
        from rclpy.duration import Duration

        from envs.ros import messages

        self.cfg, self._msgs, self._duration = cfg, messages, Duration
        self._lock = threading.Lock()
        self._last: tuple[float, bool] | None = None  # (receipt time, was it a stop)
        self._ros = NodeThread(name, cfg.use_sim_time, cfg.domain_id)
        qos = qos_profile(cfg.qos["drive"])
        self._pub = self._ros.node.create_publisher(AckermannDriveStamped, cfg.topics.drive, qos)
        self._ros.node.create_subscription(AckermannDriveStamped, cfg.topics.drive, self._on_drive, qos)
        self._ros.node.create_timer(period_s, self._check)

    def _on_drive(self, msg) -> None:
        stopped = msg.drive.speed == 0.0 and msg.drive.steering_angle == 0.0
        with self._lock:
            if self._last is None:
                log.info("drive guard armed: the first command on %s arrived", self.cfg.topics.drive)
            self._last = (self._ros.seconds(), stopped)

    def _check(self) -> None:
        with self._lock:
            last = self._last
        if last is not None and not last[1] and self._ros.seconds() - last[0] > self.cfg.guard_timeout_s:
            log.error("no drive command for %.0f ms (is the driving process alive?): stopping the car",
                      1e3 * (self._ros.seconds() - last[0]))
            self._stop()

    def stop_now(self, reason: str) -> None:
        """Publish a stop at once (callable from any thread)."""
        log.error("%s: stopping the car", reason)
        self._stop()

    def _stop(self) -> None:
        self._pub.publish(self._msgs.drive_msg(0.0, 0.0, self._ros.seconds(), self.cfg.base_frame))
        with self._lock:
            self._last = (self._ros.seconds(), True)

    def close(self) -> None:
        """Publish a final stop (after the executor thread ended), wait for delivery, destroy the node."""
        self._ros.stop_spinning()
        try:
            self._stop()
            self._pub.wait_for_all_acked(self._duration(seconds=0.5))
        finally:
            self._ros.close()

    def __enter__(self) -> "DriveGuard":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
