"""Simulated LiDAR against known geometry (envs/sim/lidar.py)."""
from __future__ import annotations

import numpy as np
import pytest

from envs.sim.lidar import Lidar, LidarConfig, simplify_closed

EXACT = LidarConfig(noise_std=0.0, mount_x=0.0)


def box(half: float = 3.0) -> np.ndarray:
    """A closed square wall with many points per side (like a boundary polyline)."""
    t = np.linspace(-half, half, 61)[:-1]
    return np.vstack([np.c_[t, -half + 0 * t], np.c_[half + 0 * t, t], np.c_[-t, half + 0 * t], np.c_[-half + 0 * t, -t]])


def test_known_wall_known_range():
    lidar = Lidar([box(3.0)], EXACT)
    ranges = lidar.scan(1.0, 0.0, 0.0)
    ahead = np.argmin(np.abs(lidar.angles))  # 1080 beams: the nearest beams are +-0.125 deg off the axis
    assert ranges[ahead] == pytest.approx(2.0 / np.cos(lidar.angles[ahead]), abs=1e-9)
    assert ranges[ahead] == pytest.approx(2.0, abs=1e-5)
    # any beam within +-45 deg hits the wall x = 3 at 2 / cos(angle)
    sel = np.abs(lidar.angles) < np.arctan2(3.0, 2.0) - 0.01
    assert np.allclose(ranges[sel], 2.0 / np.cos(lidar.angles[sel]), atol=1e-9)
    # beam straight left hits y = 3
    left = np.argmin(np.abs(lidar.angles - np.pi / 2))
    assert ranges[left] == pytest.approx(3.0 / np.cos(lidar.angles[left] - np.pi / 2), abs=1e-9)


def test_sensor_geometry_is_the_hokuyo_ust10lx():
    cfg = LidarConfig()
    lidar = Lidar([box()], cfg)
    assert len(lidar.angles) == 1080
    assert lidar.angles[-1] - lidar.angles[0] == pytest.approx(np.radians(270.0))
    assert cfg.max_range == 10.0


def test_rotation_and_mount_offset():
    lidar = Lidar([box(3.0)], LidarConfig(noise_std=0.0, mount_x=0.25))
    r = lidar.scan(0.0, 0.0, np.pi / 2)  # facing +y: the wall y = 3 is ahead, sensor 0.25 m forward
    assert r[np.argmin(np.abs(lidar.angles))] == pytest.approx(2.75, abs=1e-5)


def test_max_range_and_occlusion():
    lidar = Lidar([box(30.0), box(1.0) + np.array([4.0, 0.0])], EXACT)
    r = lidar.scan(0.0, 0.0, 0.0)
    assert r[np.argmin(np.abs(lidar.angles))] == pytest.approx(3.0, abs=1e-5)  # the near box hides the far wall
    assert r.max() == 10.0  # the far box is beyond range


def test_range_noise_is_about_one_centimetre():
    lidar = Lidar([box(3.0)], LidarConfig(mount_x=0.0), seed=1)
    samples = np.array([lidar.scan(1.0, 0.0, 0.0).copy() for _ in range(200)])
    err = samples - Lidar([box(3.0)], EXACT).scan(1.0, 0.0, 0.0)
    assert np.std(err) == pytest.approx(0.01, rel=0.1)
    assert abs(np.mean(err)) < 1e-3


def test_wall_simplification_keeps_geometry():
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    circle = np.c_[3 * np.cos(t), 3 * np.sin(t)]
    simple = simplify_closed(circle, 0.002)
    assert len(simple) < 300
    r = Lidar([circle], EXACT).scan(0.0, 0.0, 0.0)
    assert np.allclose(r, 3.0, atol=0.0025)


def test_scan_on_the_track_sees_walls(c_track):
    from envs.sim import SimCar

    car = SimCar(c_track)
    scan = car.scan()
    assert scan.ranges.shape == (1080,)
    assert scan.ranges.min() > 0.3  # the car starts on the raceline, away from the walls
    assert np.all(scan.ranges <= 10.0)
