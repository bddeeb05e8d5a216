"""The ``ros`` node of ``conf/env/ros.yaml``: topics, QoS, frame conventions and safety limits.

Defaults match common F1TENTH ROS 2 stacks (ForzaETH: ``/car_state/odom``, ``/scan``, ``/drive``).
QoS is either a preset name (``sensor_data``, ``default``, ``system_default``, ``best_available``) or
a mapping of ``reliability`` (reliable | best_effort), ``durability`` (volatile | transient_local),
``history`` (keep_last | keep_all) and ``depth``. A best-effort subscriber matches both reliable
and best-effort publishers (not the reverse), hence the car's best-effort sensor subscriptions.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

QOS_PRESETS = ("sensor_data", "default", "system_default", "best_available")
_QOS_CHOICES = {"reliability": ("reliable", "best_effort"), "durability": ("volatile", "transient_local"),
                "history": ("keep_last", "keep_all")}
TWIST_FRAMES = ("child", "parent")


def validate_qos(name: str, spec: Any) -> None:
    """Raise ``ValueError`` for a QoS spec that :func:`qos_profile` could not build."""
    if isinstance(spec, str):
        if spec not in QOS_PRESETS:
            raise ValueError(f"ros.qos.{name}: unknown preset {spec!r}; use one of {QOS_PRESETS} or a mapping")
        return
    if not isinstance(spec, Mapping):
        raise ValueError(f"ros.qos.{name}: expected a preset name or a mapping, got {spec!r}")
    for key, value in spec.items():
        if key == "depth":
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"ros.qos.{name}.depth must be a positive integer, got {value!r}")
        elif key in _QOS_CHOICES:
            if value not in _QOS_CHOICES[key]:
                raise ValueError(f"ros.qos.{name}.{key}: {value!r} is not one of {_QOS_CHOICES[key]}")
        else:
            raise ValueError(f"ros.qos.{name}: unknown key {key!r} (reliability, durability, history, depth)")


def qos_profile(spec: str | Mapping[str, Any]):
    """An ``rclpy.qos.QoSProfile`` from a validated spec (imports rclpy)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSPresetProfiles, QoSProfile, ReliabilityPolicy

    if isinstance(spec, str):
        return QoSPresetProfiles.get_from_short_key(spec)
    return QoSProfile(
        depth=int(spec.get("depth", 10)),
        reliability=ReliabilityPolicy.get_from_short_key(spec.get("reliability", "reliable")),
        durability=DurabilityPolicy.get_from_short_key(spec.get("durability", "volatile")),
        history=HistoryPolicy.get_from_short_key(spec.get("history", "keep_last")),
    )


@dataclass(frozen=True)
class Topics:
    odom: str = "/car_state/odom"  # nav_msgs/Odometry: pose in the map frame, twist in the car frame
    scan: str = "/scan"  # sensor_msgs/LaserScan
    drive: str = "/drive"  # ackermann_msgs/AckermannDriveStamped (published)


def _default_qos() -> dict[str, Any]:
    return {"odom": {"reliability": "best_effort", "depth": 5}, "scan": "sensor_data",
            "drive": {"reliability": "reliable", "depth": 10}}


@dataclass(frozen=True)
class RosConfig:
    """Everything the ROS car needs besides the vehicle's actuator limits."""

    node_name: str = "residual_racing_car"
    domain_id: int | None = None  # None: ROS_DOMAIN_ID from the environment (default 0)
    use_sim_time: bool = False  # True: follow /clock (a ROS simulator's time) instead of the wall clock
    topics: Topics = field(default_factory=Topics)
    qos: dict[str, Any] = field(default_factory=_default_qos)
    map_frame: str = "map"  # frame of the odometry pose = the frame of the track files; other frames fault ("": any)
    scan_frame: str = ""  # the LiDAR's frame: scans in another frame fault ("": any)
    base_frame: str = "base_link"  # the car's frame (odometry child frame, drive command frame)
    twist_frame: str = "child"  # odometry twist in the car frame (REP 105), or "parent": in the map frame
    rear_axle_offset: float | None = None  # pose reference point -> rear axle [m]; None: vehicle.l_r (CG pose)
    stale_odom_s: float = 0.1  # older odometry stops the car and truncates the episode
    command_timeout_s: float = 0.2  # no command from the control loop this long: the car is stopped
    guard_timeout_s: float = 0.4  # the runner's guard: no command on the drive topic this long, stop
    wait_for_data_s: float = 10.0  # at start (no odometry yet): how long to wait for fresh odometry
    reconnect_timeout_s: float | None = 300.0  # after a fault (the car silent: a battery swap): how long; None: forever
    clock_jump_tolerance_s: float = 0.05  # an odometry stamp or the clock going back by more: fault
    wait_for_scan: bool = True  # ... and for a first scan (scan-based controllers need one)

    def __post_init__(self):
        for name in ("odom", "scan", "drive"):
            validate_qos(name, self.qos.get(name))
        if self.twist_frame not in TWIST_FRAMES:
            raise ValueError(f"ros.twist_frame: {self.twist_frame!r} is not one of {TWIST_FRAMES}")
        for name in ("stale_odom_s", "command_timeout_s", "guard_timeout_s", "wait_for_data_s",
                     "clock_jump_tolerance_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ros.{name} must be positive, got {getattr(self, name)!r}")
        if self.reconnect_timeout_s is not None and not self.reconnect_timeout_s > 0:
            raise ValueError(f"ros.reconnect_timeout_s must be positive or null (wait forever), "
                             f"got {self.reconnect_timeout_s!r}")

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any] | None) -> "RosConfig":
        m = dict(m or {})
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(m) - known)
        if unknown:
            raise ValueError(f"unknown ros config keys {unknown}; known: {sorted(known)}")
        if "topics" in m:
            topics = dict(m["topics"] or {})
            bad = sorted(set(topics) - {f.name for f in dataclasses.fields(Topics)})
            if bad:
                raise ValueError(f"unknown ros.topics keys {bad}; known: odom, scan, drive")
            m["topics"] = Topics(**topics)
        if "qos" in m:
            m["qos"] = {**_default_qos(), **dict(m["qos"] or {})}
        return cls(**m)
