"""The real car: the ``Car`` port over rclpy (odometry and LiDAR in, Ackermann drive commands out).

    car = RosCar(RosConfig.from_mapping(cfg["ros"]), VehicleParams.from_mapping(cfg["vehicle"]))

The node lives in the process that drives (the acting process of a training run) with its
executor thread (``envs.ros.runtime.NodeThread``). Time is the node's clock: the wall clock by
default, ``/clock`` with ``use_sim_time``; the port's seconds count from the car's start
(``t0``), so they stay small like the simulator's.

Safety, independent of what the caller does:

* every command is clipped to the actuator limits (``vehicle.max_steer``, ``vehicle.v_max``);
* odometry older than ``stale_odom_s`` or with a NaN/inf field: the car publishes a stop and
  enters a fault; ``state()``/``send()`` then raise :class:`~envs.car.CarFault` (the RL env ends
  the episode truncated) until :meth:`wait_ready` has seen fresh, finite odometry again. While the
  car is driving, a watchdog timer in the executor thread checks this at 50 Hz, so the stop goes
  out within the limit even while the control loop is blocked (back-pressure, a slow policy);
* no command from the control loop for ``command_timeout_s``: the watchdog publishes a stop;
* :meth:`halt_when`: a condition polled by the watchdog (e.g. "the training run is stopping");
  once it holds, the car stops for good: every later command is replaced by a stop;
* on every exit (``close()``, interpreter exit after Ctrl-C, SIGTERM or an exception) the last
  command published is a stop: ``close`` ends the executor thread first, then publishes the stop
  and waits for the subscribers' acknowledgement.
"""
from __future__ import annotations

import atexit
import logging
import math
import threading
import time
from collections import deque
from typing import Callable

from envs.car import Car, CarFault, CarState, Scan
from envs.ros.config import RosConfig, qos_profile
from envs.ros.runtime import NodeThread, exit_on_sigterm, require_ros
from envs.sim.vehicle import VehicleParams

log = logging.getLogger("envs.ros.car")

WATCHDOG_PERIOD_S = 0.02


class RosCar(Car):
    """``Car`` over ROS 2: subscribes to odometry and scans, publishes AckermannDriveStamped.

    Capabilities (see ``Car``): it cannot be teleported (``can_teleport`` False: a person has to carry it),
    and it stops itself: :meth:`halt_when` is polled by the watchdog.
    """

    can_teleport = False

    def __init__(self, cfg: RosConfig = RosConfig(), vehicle: VehicleParams = VehicleParams()):
        require_ros()
        from ackermann_msgs.msg import AckermannDriveStamped
        from nav_msgs.msg import Odometry
        from rclpy.duration import Duration
        from sensor_msgs.msg import LaserScan

        from envs.ros import messages

        self.cfg, self.vehicle, self._msgs, self._duration = cfg, vehicle, messages, Duration
        self.rear_axle_offset = vehicle.l_r if cfg.rear_axle_offset is None else cfg.rear_axle_offset
        self._lock = threading.Lock()  # odometry/scan/fault state, and publishing
        self._odom: CarState | None = None
        self._scan: Scan | None = None
        self._fault: str | None = None
        self._halted: str | None = None
        self._halt_when: Callable[[], str | None] | None = None
        self._last_cmd: tuple[float, float, float] | None = None  # (car time, steer, speed)
        self._closed = False
        self.published = 0  # drive commands published (stops included)
        #: per topic, the latest arrivals: (header stamp, age at arrival = now - stamp) [s] (benchmarks.ros_roundtrip)
        self.arrivals = {"odom": deque(maxlen=10_000), "scan": deque(maxlen=10_000)}
        self._ros = NodeThread(cfg.node_name, cfg.use_sim_time, cfg.domain_id)
        self.t0 = 0.0 if cfg.use_sim_time else self._ros.seconds()
        node = self._ros.node
        self._pub = node.create_publisher(AckermannDriveStamped, cfg.topics.drive, qos_profile(cfg.qos["drive"]))
        node.create_subscription(Odometry, cfg.topics.odom, self._on_odom, qos_profile(cfg.qos["odom"]))
        node.create_subscription(LaserScan, cfg.topics.scan, self._on_scan, qos_profile(cfg.qos["scan"]))
        node.create_timer(WATCHDOG_PERIOD_S, self._watchdog)
        atexit.register(self.close)
        exit_on_sigterm()
        try:
            self.wait_ready()
        except BaseException:
            self.close()
            raise

    # --- callbacks (executor thread) ------------------------------------------------------------
    def _on_odom(self, msg) -> None:
        st = self._msgs.odom_to_state(msg, self.t0, self.cfg.twist_frame)
        with self._lock:
            self._odom = st
            self.arrivals["odom"].append((st.t, self.now() - st.t))
        if not st.is_finite() and self._driving():
            self._trip(f"non-finite odometry on {self.cfg.topics.odom}: {st}")

    def _on_scan(self, msg) -> None:
        scan = self._msgs.scan_from_msg(msg, self.t0)
        with self._lock:
            self._scan = scan
            self.arrivals["scan"].append((scan.t, self.now() - scan.t))

    def _watchdog(self) -> None:
        if self._halt_when is not None and self._halted is None:
            reason = self._halt_when()
            if reason:
                self.halt(reason)
        if not self._driving():
            return  # idle or stopped: nothing to stop (state() and send() check for themselves)
        with self._lock:
            odom, last = self._odom, self._last_cmd
        problem = self._odom_problem(odom)
        if problem:
            self._trip(problem)
        elif self.now() - last[0] > self.cfg.command_timeout_s:
            log.warning("no drive command for %.0f ms: stopping the car", 1e3 * (self.now() - last[0]))
            self._publish(0.0, 0.0)

    # --- safety -----------------------------------------------------------------------------------
    def _driving(self) -> bool:
        """Whether this car's last command moves the car. An idle car (e.g. the runner's between its
        protocol runs) never publishes on its own: its process may be starved while another drives."""
        last = self._last_cmd
        return last is not None and last[1:] != (0.0, 0.0)

    def _odom_problem(self, st: CarState | None) -> str | None:
        if st is None:
            return f"no odometry on {self.cfg.topics.odom}"
        if not st.is_finite():
            return f"non-finite odometry on {self.cfg.topics.odom}: {st}"
        age = self.now() - st.t
        if age > self.cfg.stale_odom_s:
            return (f"odometry on {self.cfg.topics.odom} is {1e3 * age:.0f} ms old "
                    f"(limit {1e3 * self.cfg.stale_odom_s:.0f} ms)")
        return None

    def _trip(self, reason: str) -> None:
        """Enter the fault state (logged once) and command a stop."""
        with self._lock:
            first, self._fault = self._fault is None, self._fault or reason
        if first:
            log.error("car fault, stopping: %s", reason)
        self._publish(0.0, 0.0)

    def _publish(self, steer: float, speed: float) -> None:
        with self._lock:
            if self._closed:
                return
            now = self.now()
            self._pub.publish(self._msgs.drive_msg(steer, speed, now + self.t0, self.cfg.base_frame))
            self.published += 1
            self._last_cmd = (now, steer, speed)

    def halt_when(self, condition: Callable[[], str | None]) -> None:
        """Poll ``condition`` at the watchdog rate; when it returns a reason, :meth:`halt`."""
        self._halt_when = condition

    def halt(self, reason: str) -> None:
        """Stop for good: publish a stop now and replace every later command by a stop."""
        if self._halted is None:
            log.warning("halting the car: %s", reason)
        self._halted = reason
        self._publish(0.0, 0.0)

    @property
    def fault(self) -> str | None:
        """Why the car is stopped in a fault, or None."""
        return self._fault

    # --- Car port ---------------------------------------------------------------------------------
    def now(self) -> float:
        return self._ros.seconds() - self.t0

    def state(self) -> CarState:
        with self._lock:
            st, fault = self._odom, self._fault
        problem = fault or self._odom_problem(st)
        if problem:
            self._trip(problem)
            raise CarFault(problem)
        return st

    def scan(self) -> Scan | None:
        with self._lock:
            return self._scan

    def send(self, steer: float, speed: float) -> None:
        if not (math.isfinite(steer) and math.isfinite(speed)):
            self._publish(0.0, 0.0)
            raise ValueError(f"non-finite command: steer={steer}, speed={speed} (the car was stopped)")
        if self._fault:
            self._publish(0.0, 0.0)
            raise CarFault(self._fault)
        if self._halted:
            self._publish(0.0, 0.0)
            return
        v = self.vehicle
        self._publish(min(max(steer, -v.max_steer), v.max_steer), min(max(speed, -v.v_max), v.v_max))

    def advance_to(self, t: float) -> None:
        if self.cfg.use_sim_time:
            while self.now() < t and self._ros.context.ok():
                time.sleep(1e-3)
            return
        wait = t - self.now()
        if wait > 0:
            time.sleep(wait)

    def wait_ready(self) -> None:
        """Block until odometry is fresh and finite, a scan has arrived (if configured) and something
        subscribes to the drive topic; then clear a fault.

        Raises :class:`CarFault` after ``wait_for_data_s`` without it (is the state estimator running,
        are topic names and QoS right?).
        """
        deadline = time.monotonic() + self.cfg.wait_for_data_s
        while True:
            with self._lock:
                st, scan = self._odom, self._scan
            problem = self._odom_problem(st)
            if problem is None and self.cfg.wait_for_scan and scan is None:
                problem = f"no scan on {self.cfg.topics.scan}"
            if problem is None and self._pub.get_subscription_count() == 0:
                problem = f"nobody subscribes to {self.cfg.topics.drive} (is the motor/servo stack running?)"
            if problem is None:
                with self._lock:
                    if self._fault:
                        log.warning("car ready again after: %s", self._fault)
                    self._fault = None
                return
            if time.monotonic() > deadline:
                raise CarFault(f"car not ready after {self.cfg.wait_for_data_s:.1f} s: {problem}")
            time.sleep(0.005)

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """End the executor thread, publish a final stop, wait for its delivery, destroy the node."""
        if self._closed:
            return
        self._ros.stop_spinning()
        try:
            self._publish(0.0, 0.0)
            self._pub.wait_for_all_acked(self._duration(seconds=0.5))
        finally:
            self._closed = True
            self._ros.close()
            atexit.unregister(self.close)


_shared: RosCar | None = None


def shared_car(cfg: RosConfig, vehicle: VehicleParams) -> RosCar:
    """This process's car: one node per process and configuration, handed out ready to drive.

    Entry points build a car per phase (baseline, deployment) without closing it; a second node on
    the same drive topic in the same process would only duplicate subscriptions and watchdogs.
    """
    global _shared
    if _shared is not None and not _shared.closed and _shared.cfg == cfg and _shared.vehicle == vehicle:
        _shared.wait_ready()
        return _shared
    if _shared is not None:
        _shared.close()
    _shared = RosCar(cfg, vehicle)
    return _shared
