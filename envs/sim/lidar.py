"""Simulated 2D LiDAR (Hokuyo UST-10LX-like) by exact ray/segment intersection.

Instead of ray marching on a distance-transform image (f1tenth_gym), each wall segment near the
sensor is rasterised into the beams its angular interval covers ("polar z-buffer"): the cost is
one pass over nearby segments plus the few beams each one covers, and ranges are exact.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np


@dataclass(frozen=True)
class LidarConfig:
    n_beams: int = 1080
    fov: float = 1.5 * np.pi  # 270 degrees
    max_range: float = 10.0
    min_range: float = 0.06
    noise_std: float = 0.01
    mount_x: float = 0.1  # sensor ahead of the centre of gravity along the car's x axis [m]
    wall_offset: float = 0.0  # barriers pushed outward from the track boundaries [m]
    wall_tolerance: float = 0.002  # max deviation when simplifying wall polylines [m]

    @property
    def angle_min(self) -> float:
        return -0.5 * self.fov

    @property
    def angle_increment(self) -> float:
        return self.fov / (self.n_beams - 1)


def simplify_closed(poly: np.ndarray, tol: float) -> np.ndarray:
    """Greedy decimation of a closed polyline keeping every dropped point within ``tol`` of its chord."""
    keep = [0]
    n = len(poly)
    i = 0
    while i < n:
        j = i + 2
        while j <= n:
            a, b = poly[i], poly[j % n]
            seg = b - a
            norm = np.hypot(*seg)
            mid = poly[i + 1:j]
            dev = np.abs(seg[0] * (mid[:, 1] - a[1]) - seg[1] * (mid[:, 0] - a[0])) / max(norm, 1e-12)
            if dev.max() > tol:
                break
            j += 1
        i = j - 1
        if i < n:
            keep.append(i)
    return poly[sorted(set(keep))]


def wall_segments(walls: list[np.ndarray], tol: float) -> np.ndarray:
    """(M, 4) array of segments x0, y0, x1, y1 from closed wall polylines."""
    segs = []
    for w in walls:
        p = simplify_closed(w, tol) if tol > 0 else w
        q = np.roll(p, -1, axis=0)
        segs.append(np.hstack([p, q]))
    return np.ascontiguousarray(np.vstack(segs))


@numba.njit(cache=True)
def seed_noise(seed: int) -> None:
    np.random.seed(seed)


@numba.njit(cache=True, fastmath=True)
def cast(segments: np.ndarray, x: float, y: float, yaw: float, angle_min: float, inc: float, dirs: np.ndarray,
         max_range: float, min_range: float, noise_std: float, out: np.ndarray) -> None:
    """Fill ``out`` (n,) with ranges of beams at angles angle_min + i*inc (unit vectors ``dirs``) in the sensor frame."""
    n = dirs.shape[0]
    for i in range(n):
        out[i] = max_range
    c, s = np.cos(yaw), np.sin(yaw)
    angle_max = angle_min + inc * (n - 1)
    for k in range(segments.shape[0]):
        ax = segments[k, 0] - x
        ay = segments[k, 1] - y
        bx = segments[k, 2] - x
        by = segments[k, 3] - y
        # Into the sensor frame.
        x0 = c * ax + s * ay
        y0 = -s * ax + c * ay
        x1 = c * bx + s * by
        y1 = -s * bx + c * by
        ex = x1 - x0
        ey = y1 - y0
        seg_len = np.sqrt(ex * ex + ey * ey)
        if min(x0 * x0 + y0 * y0, x1 * x1 + y1 * y1) > (max_range + seg_len) ** 2:
            continue
        a0 = np.arctan2(y0, x0)
        a1 = np.arctan2(y1, x1)
        lo = min(a0, a1)
        hi = max(a0, a1)
        if hi - lo > np.pi:  # the segment straddles the rear (+-pi): two pieces
            _fill(x0, y0, ex, ey, hi, np.pi, angle_min, angle_max, inc, dirs, out)
            _fill(x0, y0, ex, ey, -np.pi, lo, angle_min, angle_max, inc, dirs, out)
        else:
            _fill(x0, y0, ex, ey, lo, hi, angle_min, angle_max, inc, dirs, out)
    if noise_std > 0.0:
        for i in range(n):
            if out[i] < max_range:
                out[i] += noise_std * np.random.standard_normal()
    for i in range(n):
        out[i] = min(max(out[i], min_range), max_range)


@numba.njit(cache=True, fastmath=True, inline="always")
def _fill(x0, y0, ex, ey, lo, hi, angle_min, angle_max, inc, dirs, out):
    if hi < angle_min or lo > angle_max:
        return
    i0 = max(int(np.ceil((lo - angle_min) / inc)), 0)
    i1 = min(int(np.floor((hi - angle_min) / inc)), dirs.shape[0] - 1)
    num = x0 * ey - y0 * ex  # cross(p0, e)
    for i in range(i0, i1 + 1):
        dx = dirs[i, 0]
        dy = dirs[i, 1]
        den = dx * ey - dy * ex  # cross(dir, e)
        if den == 0.0:
            continue
        t = num / den
        if 0.0 < t < out[i]:
            out[i] = t


class Lidar:
    """A LiDAR bound to a set of walls."""

    def __init__(self, walls: list[np.ndarray], cfg: LidarConfig = LidarConfig(), seed: int | None = None):
        self.cfg = cfg
        self.segments = wall_segments(walls, cfg.wall_tolerance)
        self.angles = cfg.angle_min + cfg.angle_increment * np.arange(cfg.n_beams)
        self._dirs = np.ascontiguousarray(np.stack([np.cos(self.angles), np.sin(self.angles)], axis=1))
        if seed is not None:
            seed_noise(seed)

    def scan(self, x: float, y: float, yaw: float, out: np.ndarray | None = None) -> np.ndarray:
        """Ranges at a car pose (centre of gravity x, y, yaw); the sensor sits ``mount_x`` ahead."""
        cfg = self.cfg
        if out is None:
            out = np.empty(cfg.n_beams)
        sx = x + cfg.mount_x * np.cos(yaw)
        sy = y + cfg.mount_x * np.sin(yaw)
        cast(self.segments, sx, sy, yaw, cfg.angle_min, cfg.angle_increment, self._dirs,
             cfg.max_range, cfg.min_range, cfg.noise_std, out)
        return out
