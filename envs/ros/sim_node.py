"""The built-in simulator as a ROS 2 node (the paper's "real-time F1TENTH ROS simulator").

    python -m envs.ros.sim_node                          # C-track, Turbo tires, topics of conf/env/ros.yaml
    python -m envs.ros.sim_node track=y_track clock=true rate=2   # publish /clock, twice real time
    kill -USR1 <pid>                                     # a battery swap: silent until the next SIGUSR1

Publishes the simulated car's state estimate as ``nav_msgs/Odometry`` and its LiDAR as
``sensor_msgs/LaserScan``, and applies ``ackermann_msgs/AckermannDriveStamped`` commands (through
the simulator's actuation delay and servo lag). It runs on the wall clock (or, with ``clock=true``,
publishes its own time on ``/clock`` at ``rate`` times the wall clock). With it the whole
on-board system runs over real DDS on one machine: ``python -m pipeline.ros_run`` in another shell.
SIGUSR1 toggles :attr:`SimBridge.silent`: the simulated car goes on (applying the commands it gets,
e.g. the stop) but publishes no odometry and no scans, as a car during a battery swap.
"""
from __future__ import annotations

import json
import logging
import signal
import threading
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from envs.ros.config import RosConfig, qos_profile
from envs.ros.runtime import NodeThread, exit_on_sigterm, require_ros
from envs.sim.car import SimCar
from envs.world import make_car, make_tires, make_track

log = logging.getLogger("envs.ros.sim_node")

_RELIABLE = {"reliability": "reliable", "depth": 10}  # a reliable publisher matches every subscriber


class SimBridge:
    """A ``SimCar`` behind ROS topics, stepped on the wall clock by :meth:`run`."""

    def __init__(self, car: SimCar, cfg: RosConfig, odom_rate_hz: float = 50.0, scan_rate_hz: float = 40.0,
                 publish_clock: bool = False, rate: float = 1.0):
        require_ros()
        from ackermann_msgs.msg import AckermannDriveStamped
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import LaserScan

        from envs.ros import messages

        if odom_rate_hz <= 0 or scan_rate_hz <= 0 or rate <= 0:
            raise ValueError("odom_rate_hz, scan_rate_hz and rate must be positive")
        if rate != 1.0 and not publish_clock:
            raise ValueError("rate != 1 needs clock=true: without /clock the car follows the wall clock")
        self.car, self.cfg, self._msgs, self._clock_msg = car, cfg, messages, Clock
        self.odom_period, self.scan_period, self.rate = 1.0 / odom_rate_hz, 1.0 / scan_rate_hz, rate
        self._lock = threading.Lock()  # the simulator is stepped by run() and commanded by the callback
        self._ros = NodeThread("sim_node", use_sim_time=False, domain_id=cfg.domain_id)
        node = self._ros.node
        self._odom_pub = node.create_publisher(Odometry, cfg.topics.odom, qos_profile(_RELIABLE))
        self._scan_pub = node.create_publisher(LaserScan, cfg.topics.scan, qos_profile(_RELIABLE))
        self._clock_pub = node.create_publisher(Clock, "/clock", qos_profile(_RELIABLE)) if publish_clock else None
        node.create_subscription(AckermannDriveStamped, cfg.topics.drive, self._on_drive, qos_profile(cfg.qos["drive"]))
        self.t_base = 0.0 if publish_clock else self._ros.seconds()  # ROS time of simulation time 0
        self.stats = {"odom": 0, "scan": 0, "commands": 0, "rejected": 0, "command_latency_s": []}
        self.silent = False  # True: no odometry or scans (a battery swap), the simulation goes on

    def toggle_silence(self, *_) -> None:
        """Signal handler (SIGUSR1): start or end a silence."""
        self.silent = not self.silent
        log.warning("sim node: %s", "silent (no odometry, no scans)" if self.silent else "publishing again")

    def _on_drive(self, msg) -> None:
        latency = self._ros.seconds() - self._msgs.seconds(msg.header.stamp) if self._clock_pub is None else None
        try:
            with self._lock:
                self.car.send(msg.drive.steering_angle, msg.drive.speed)
        except ValueError as e:  # a motor controller ignores garbage
            self.stats["rejected"] += 1
            log.warning("rejected drive command: %s", e)
            return
        self.stats["commands"] += 1
        if latency is not None:
            self.stats["command_latency_s"].append(latency)

    def step(self, t: float, publish_odom: bool, publish_scan: bool) -> None:
        """Advance the simulation to ``t`` and publish what the car's sensors see then."""
        with self._lock:
            self.car.advance_to(t)
            st = self.car.state() if publish_odom else None
            scan = self.car.scan() if publish_scan else None
        stamp = self.t_base + t
        if self.silent:
            st = scan = None
        if self._clock_pub is not None:
            msg = self._clock_msg()
            msg.clock = self._msgs.to_time(stamp)
            self._clock_pub.publish(msg)
        if st is not None:
            self._odom_pub.publish(self._msgs.state_to_odom(st, stamp, self.cfg.map_frame or "map", self.cfg.base_frame))
            self.stats["odom"] += 1
        if scan is not None:
            lid = self.car.lidar.cfg
            frame = self.cfg.scan_frame or "laser"
            self._scan_pub.publish(self._msgs.scan_to_msg(scan, stamp, frame, lid.min_range, lid.max_range,
                                                          1.0 / self.scan_period))
            self.stats["scan"] += 1

    def run(self, duration: float | None = None) -> None:
        """Publish odometry and scans at their rates on the wall clock (``rate`` times faster with /clock)
        until ``duration`` [s of wall time] or an exception (Ctrl-C, SIGTERM)."""
        wall0, k_odom, k_scan = time.monotonic(), 1, 1
        has_lidar = self.car.lidar is not None
        while True:
            t_odom, t_scan = k_odom * self.odom_period, k_scan * self.scan_period if has_lidar else float("inf")
            t = min(t_odom, t_scan)
            if duration is not None and t > duration * self.rate:
                return
            wait = wall0 + t / self.rate - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            elif wait < -MAX_LAG_S and self._clock_pub is not None:
                # stalled (a busy computer) while /clock is the time: go on from now instead of racing to catch up,
                # so /clock never runs faster than `rate`; on the wall clock the stamps must stay wall time
                wall0 -= wait
            odom_due, scan_due = t_odom <= t + 1e-9, t_scan <= t + 1e-9
            self.step(t, odom_due, scan_due)
            k_odom += odom_due
            k_scan += scan_due

    def close(self) -> None:
        self._ros.close()


MAX_LAG_S = 0.05  # s of wall time the node may fall behind its schedule before it drops the lag (/clock mode)


def write_stats(path: Path, stats: dict) -> None:
    import numpy as np

    lat = np.asarray(stats["command_latency_s"])
    out = {k: v for k, v in stats.items() if k != "command_latency_s"}
    if lat.size:
        out.update(command_latency_median_ms=1e3 * float(np.median(lat)),
                   command_latency_p99_ms=1e3 * float(np.percentile(lat, 99)))
    Path(path).write_text(json.dumps(out, indent=1))


@hydra.main(config_path="../../conf", config_name="sim_node", version_base="1.3")
def main(cfg: DictConfig) -> None:

    c = OmegaConf.to_container(cfg, resolve=True)
    exit_on_sigterm()
    tires = make_tires(c["tires"])
    track = make_track(c["track"], tires)
    car = make_car({**c["env"], "name": "sim"}, track, tires, seed=c["seed"])
    bridge = SimBridge(car, RosConfig.from_mapping(c["env"].get("ros")), c["odom_rate_hz"], c["scan_rate_hz"],
                       c["clock"], c["rate"])
    signal.signal(signal.SIGUSR1, bridge.toggle_silence)
    log.info("sim node: %s, %s tires; odometry %s, scan %s, commands %s", track.name, tires.name,
             bridge.cfg.topics.odom, bridge.cfg.topics.scan, bridge.cfg.topics.drive)
    try:
        bridge.run(c["duration"])
    except KeyboardInterrupt:
        pass
    finally:
        bridge.close()
        if c["stats"]:
            write_stats(Path(c["stats"]), bridge.stats)


if __name__ == "__main__":
    main()
