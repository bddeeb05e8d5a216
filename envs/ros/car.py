"""The real car: the ``Car`` port over rclpy (odometry and LiDAR in, Ackermann drive commands out).

    car = RosCar(RosConfig.from_mapping(cfg["ros"]), VehicleParams.from_mapping(cfg["vehicle"]))

The node lives in the process that drives (the acting process of a training run) with its
executor thread (``envs.ros.runtime.NodeThread``). Time is the node's clock: the wall clock by
default, ``/clock`` with ``use_sim_time``; the port's seconds count from the car's start
(``t0``), so they stay small like the simulator's.

Safety, independent of what the caller does:

* every command is clipped to the actuator limits (``vehicle.max_steer``, ``vehicle.v_max``);
* odometry older than ``stale_odom_s`` (the car went silent), with a NaN/inf field, in another
  frame than ``map_frame``, or with a stamp that jumps back by more than ``clock_jump_tolerance_s``
  (so does the clock itself, e.g. ``/clock``); a scan in another frame than ``scan_frame`` (if set):
  the car publishes a stop and enters a fault (logged once, counted by kind in :attr:`faults`);
  ``state()``/``send()`` then raise :class:`~envs.car.CarFault` (the RL env ends the episode
  truncated) until :meth:`wait_ready` has seen fresh, good odometry again. While the car is
  driving, a watchdog timer in the executor thread checks this at 50 Hz, so the stop goes out
  within the limit even while the control loop is blocked (back-pressure, a slow policy); no
  message, however malformed, raises in the executor thread;
* a battery swap is the car going silent for 30-120 s: after a fault, :meth:`wait_ready` waits up
  to ``reconnect_timeout_s`` (default 300 s, None: forever) for odometry, logging every 10 s, and
  the run goes on in the same battery; past it, a :class:`CarFault` says how to resume the run;
* no command from the control loop for ``command_timeout_s``: the watchdog publishes a stop;
* :meth:`halt_when`: a condition polled by the watchdog and by :meth:`wait_ready` (e.g. "the
  training run is stopping"); once it holds, the car stops for good: every later command is
  replaced by a stop, and a waiting :meth:`wait_ready` raises at once;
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
from pathlib import Path
from typing import Callable

from envs.car import Car, CarFault, CarState, Scan
from envs.ros.config import RosConfig, qos_profile
from envs.ros.runtime import NodeThread, exit_on_sigterm, require_ros
from envs.sim.vehicle import VehicleParams

log = logging.getLogger("envs.ros.car")

WATCHDOG_PERIOD_S = 0.02
WAIT_LOG_PERIOD_S = 10.0  # wait_ready's "still waiting" log line
SIM_TIME_SILENCE_S = 1.0  # with use_sim_time: no odometry for this long of wall time is a silent car too
FAULT_KINDS = ("silent", "nan", "frame", "clock", "scan_frame")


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
        self._odom_issue: tuple[str, str] | None = None  # (kind, reason) of the latest odometry message, if bad
        self._scan_issue: tuple[str, str] | None = None
        self._odom_arrival: float | None = None  # monotonic time of the latest odometry message
        self._had_odom = False  # good odometry arrived once: later waits are reconnections (battery swap)
        self._last_now: float | None = None  # the clock at the previous watchdog tick (jumps back?)
        #: faults so far, by kind (silent, nan, frame, clock, scan_frame)
        self.faults: dict[str, int] = dict.fromkeys(FAULT_KINDS, 0)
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
        topic, cfg = self.cfg.topics.odom, self.cfg
        st = self._msgs.odom_to_state(msg, self.t0, cfg.twist_frame)
        frame = msg.header.frame_id
        with self._lock:
            prev = self._odom
            if not st.is_finite():
                issue = ("nan", f"non-finite odometry on {topic}: {st}")
            elif cfg.map_frame and frame != cfg.map_frame:
                issue = ("frame", f"odometry on {topic} in frame {frame!r}, expected {cfg.map_frame!r} "
                                  "(env.ros.map_frame)")
            elif prev is not None and math.isfinite(prev.t) and st.t < prev.t - cfg.clock_jump_tolerance_s:
                issue = ("clock", f"odometry stamp on {topic} jumped back by {prev.t - st.t:.3f} s "
                                  f"(tolerance {cfg.clock_jump_tolerance_s:g} s)")
            else:
                issue = None
            self._odom, self._odom_issue, self._odom_arrival = st, issue, time.monotonic()
            self.arrivals["odom"].append((st.t, self.now() - st.t))
        if issue is not None and self._driving():
            self._trip(*issue)

    def _on_scan(self, msg) -> None:
        scan = self._msgs.scan_from_msg(msg, self.t0)
        frame, expected = msg.header.frame_id, self.cfg.scan_frame
        issue = None
        if expected and frame != expected:
            issue = ("scan_frame", f"scan on {self.cfg.topics.scan} in frame {frame!r}, expected {expected!r} "
                                   "(env.ros.scan_frame)")
        with self._lock:
            self._scan_issue = issue
            if issue is None:
                self._scan = scan
            self.arrivals["scan"].append((scan.t, self.now() - scan.t))
        if issue is not None and self._driving():
            self._trip(*issue)

    def _poll_halt(self) -> None:
        if self._halt_when is not None and self._halted is None:
            reason = self._halt_when()
            if reason:
                self.halt(reason)

    def _watchdog(self) -> None:
        self._poll_halt()
        now, tol = self.now(), self.cfg.clock_jump_tolerance_s
        back = None if self._last_now is None else self._last_now - now
        self._last_now = now
        driving = self._driving()
        if back is not None and back > tol:
            reason = f"the clock went back by {back:.3f} s (tolerance {tol:g} s; /clock or the system time)"
            if driving:
                self._trip("clock", reason)
                return
            log.warning("%s (the car was not driving)", reason)
        if not driving:
            return  # idle or stopped: nothing to stop (state() and send() check for themselves)
        with self._lock:
            odom, last = self._odom, self._last_cmd
        problem = self._odom_problem(odom)
        if problem:
            self._trip(*problem)
        elif self.now() - last[0] > self.cfg.command_timeout_s:
            log.warning("no drive command for %.0f ms: stopping the car", 1e3 * (self.now() - last[0]))
            self._publish(0.0, 0.0)

    # --- safety -----------------------------------------------------------------------------------
    def _driving(self) -> bool:
        """Whether this car's last command moves the car. An idle car (e.g. the runner's between its
        protocol runs) never publishes on its own: its process may be starved while another drives."""
        last = self._last_cmd
        return last is not None and last[1:] != (0.0, 0.0)

    def _odom_problem(self, st: CarState | None) -> tuple[str, str] | None:
        """(kind, reason) why the latest odometry (``st``) cannot be driven on, or None."""
        cfg, topic = self.cfg, self.cfg.topics.odom
        if st is None:
            return "silent", f"no odometry on {topic}"
        with self._lock:
            issue, scan_issue, arrival = self._odom_issue, self._scan_issue, self._odom_arrival
        if issue is not None:
            return issue
        age = self.now() - st.t
        if age > cfg.stale_odom_s:
            return "silent", f"odometry on {topic} is {1e3 * age:.0f} ms old (limit {1e3 * cfg.stale_odom_s:.0f} ms)"
        if age < -cfg.clock_jump_tolerance_s:
            return "clock", f"odometry on {topic} is stamped {-age:.3f} s in the future (the clock went back?)"
        if cfg.use_sim_time and arrival is not None and time.monotonic() - arrival > max(SIM_TIME_SILENCE_S,
                                                                                          cfg.stale_odom_s):
            return "silent", (f"no odometry on {topic} for {time.monotonic() - arrival:.1f} s of wall time "
                              "(and /clock stands still?)")
        if scan_issue is not None:
            return scan_issue
        return None

    def _trip(self, kind: str, reason: str) -> None:
        """Enter the fault state (logged and counted once per occurrence) and command a stop."""
        with self._lock:
            first, self._fault = self._fault is None, self._fault or reason
            if first:
                self.faults[kind] = self.faults.get(kind, 0) + 1
                n = self.faults[kind]
        if first:
            log.error("car fault (%s #%d), stopping: %s", kind, n, reason)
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
        if fault:
            self._publish(0.0, 0.0)
            raise CarFault(fault)
        problem = self._odom_problem(st)
        if problem:
            self._trip(*problem)
            raise CarFault(problem[1])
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
                if self._fault:  # e.g. /clock stopped with the simulator: do not wait for it here
                    raise CarFault(self._fault)
                time.sleep(1e-3)
            return
        wait = t - self.now()
        if wait > 0:
            time.sleep(wait)

    def wait_ready(self) -> None:
        """Block until odometry is fresh and good, a scan has arrived (if configured) and something
        subscribes to the drive topic; then clear a fault.

        Before any good odometry (at start) it waits ``wait_for_data_s`` (is the state estimator
        running, are topic names, QoS and frames right?); after that, a wait is a reconnection
        (e.g. a battery swap: the car silent for 30-120 s) of up to ``reconnect_timeout_s`` (None:
        forever), logged every 10 s. Raises :class:`CarFault` when the time is up, and at once when
        the car is halted (:meth:`halt_when`: the run is stopping). Wall time: a wait adds nothing
        to the car's driven time (the RL env counts only steps and recoveries).
        """
        reconnect = self._had_odom
        timeout = self.cfg.reconnect_timeout_s if reconnect else self.cfg.wait_for_data_s
        start = time.monotonic()
        next_log = start + WAIT_LOG_PERIOD_S
        while True:
            problem = self._ready_problem()
            if problem is None:
                with self._lock:
                    fault, self._fault, self._had_odom = self._fault, None, True
                if fault:
                    log.warning("car ready again after %.1f s (faults so far: %s), after: %s",
                                time.monotonic() - start, self._fault_summary(), fault)
                return
            self._poll_halt()
            if self._halted:  # the run is stopping: it must not hang here (a halted car only stops anyway)
                raise CarFault(f"the car is halted ({self._halted}) while waiting for it: {problem[1]}")
            kind, reason = problem
            now = time.monotonic()
            if timeout is not None and now - start > timeout:
                raise CarFault(self._timeout_message(reconnect, timeout, now - start, kind, reason))
            if now >= next_log:
                next_log += WAIT_LOG_PERIOD_S
                if kind == "silent":
                    log.warning("waiting for odometry (car silent for %.0f s): battery swap? (%s)",
                                self._silent_s(start), reason)
                else:
                    log.warning("waiting for the car (%.0f s): %s", now - start, reason)
            time.sleep(0.005 if now - start < 1.0 else 0.05)  # Ctrl-C and SIGTERM interrupt the sleep

    def _ready_problem(self) -> tuple[str, str] | None:
        with self._lock:
            st, scan = self._odom, self._scan
        problem = self._odom_problem(st)
        if problem is None and self.cfg.wait_for_scan and scan is None:
            problem = "silent", f"no scan on {self.cfg.topics.scan}"
        if problem is None and self._pub.get_subscription_count() == 0:
            problem = "silent", f"nobody subscribes to {self.cfg.topics.drive} (is the motor/servo stack running?)"
        return problem

    def _silent_s(self, since: float) -> float:
        """Seconds since the latest odometry message (since ``since`` [monotonic] if none came)."""
        arrival = self._odom_arrival
        return time.monotonic() - (since if arrival is None else arrival)

    def _fault_summary(self) -> str:
        return ", ".join(f"{k} {n}" for k, n in self.faults.items() if n) or "none"

    def _timeout_message(self, reconnect: bool, timeout: float, waited: float, kind: str, reason: str) -> str:
        if not reconnect:
            return f"car not ready after {self.cfg.wait_for_data_s:.1f} s: {reason}"
        what = (f"the car has been silent for {self._silent_s(time.monotonic() - waited):.0f} s" if kind == "silent"
                else f"the car has not been usable for {waited:.0f} s")
        return (f"{what} (env.ros.reconnect_timeout_s={timeout:g}): {reason}; it was stopped. After fixing it, "
                f"resume the run with `python -m pipeline.ros_run resume={_run_dir_hint()}`")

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


def _run_dir_hint() -> str:
    """The run directory of this process's log file (``<run dir>/acting.log``), or a placeholder."""
    for handler in logging.getLogger().handlers:
        path = getattr(handler, "baseFilename", None)
        if path and path.endswith("acting.log"):
            return str(Path(path).parent)
    return "<run dir>"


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
