"""Conversions between ROS messages and the ``Car`` port's types (imports the message packages).

Conventions (REP 103/105): the odometry pose is the car's pose in the map frame (the frame of the
track files), its orientation a quaternion about z; the twist is in the car frame (``child``:
linear.x = v_x, linear.y = v_y, angular.z = yaw rate) unless configured as ``parent`` (map frame).
Times on the port are seconds of the car's clock: ROS time minus the car's epoch ``t0``.
"""
from __future__ import annotations

import array
import math

import numpy as np
from ackermann_msgs.msg import AckermannDriveStamped
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from sensor_msgs.msg import LaserScan

from envs.car import CarState, Scan


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def to_time(seconds: float) -> Time:
    ns = int(round(seconds * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def seconds(stamp: Time) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def odom_to_state(msg: Odometry, t0: float, twist_frame: str = "child") -> CarState:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    v_x, v_y = lin.x, lin.y
    if twist_frame == "parent":  # map-frame velocity -> car frame
        c, s = math.cos(yaw), math.sin(yaw)
        v_x, v_y = c * lin.x + s * lin.y, -s * lin.x + c * lin.y
    return CarState(seconds(msg.header.stamp) - t0, p.x, p.y, yaw, v_x, v_y, ang.z)


def state_to_odom(st: CarState, stamp: float, map_frame: str, base_frame: str) -> Odometry:
    """Odometry of a state estimate (twist in the car frame), stamped at ``stamp`` ROS seconds."""
    msg = Odometry()
    msg.header.stamp = to_time(stamp)
    msg.header.frame_id = map_frame
    msg.child_frame_id = base_frame
    pose = msg.pose.pose
    pose.position.x, pose.position.y = float(st.x), float(st.y)
    pose.orientation.z, pose.orientation.w = math.sin(0.5 * st.yaw), math.cos(0.5 * st.yaw)
    tw = msg.twist.twist
    tw.linear.x, tw.linear.y, tw.angular.z = float(st.v_x), float(st.v_y), float(st.yaw_rate)
    return msg


def scan_from_msg(msg: LaserScan, t0: float) -> Scan:
    """Scan of a LaserScan; readings outside [range_min, range_max] (inf/NaN: no return) read as range_max."""
    r = np.frombuffer(msg.ranges, dtype=np.float32).astype(float)
    r = np.where(np.isfinite(r) & (r >= msg.range_min), np.minimum(r, msg.range_max), msg.range_max)
    return Scan(seconds(msg.header.stamp) - t0, r, msg.angle_min, msg.angle_increment)


def scan_to_msg(scan: Scan, stamp: float, frame: str, range_min: float, range_max: float, rate_hz: float) -> LaserScan:
    msg = LaserScan()
    msg.header.stamp = to_time(stamp)
    msg.header.frame_id = frame
    n = len(scan.ranges)
    msg.angle_min = float(scan.angle_min)
    msg.angle_increment = float(scan.angle_increment)
    msg.angle_max = float(scan.angle_min + (n - 1) * scan.angle_increment)
    msg.scan_time = 1.0 / rate_hz
    msg.range_min, msg.range_max = float(range_min), float(range_max)
    msg.ranges = array.array("f", np.asarray(scan.ranges, dtype=np.float32).tobytes())
    return msg


def drive_msg(steer: float, speed: float, stamp: float, frame: str) -> AckermannDriveStamped:
    msg = AckermannDriveStamped()
    msg.header.stamp = to_time(stamp)
    msg.header.frame_id = frame
    msg.drive.steering_angle = float(steer)
    msg.drive.speed = float(speed)
    return msg
