"""Small planar-geometry helpers shared by tracks, simulator and controllers."""
from __future__ import annotations

import numba
import numpy as np


def wrap_angle(a):
    """Wrap an angle (or array of angles) to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def to_car_frame(points: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """Express world points (..., 2) in the car frame at pose (x, y, yaw)."""
    c, s = np.cos(yaw), np.sin(yaw)
    dx = points[..., 0] - x
    dy = points[..., 1] - y
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


@numba.njit(cache=True)
def point_in_polygon(x: float, y: float, poly: np.ndarray) -> bool:
    """Even-odd ray casting test of (x, y) against a closed polygon (N, 2)."""
    inside = False
    n = poly.shape[0]
    j = n - 1
    for i in range(n):
        yi = poly[i, 1]
        yj = poly[j, 1]
        if (yi > y) != (yj > y):
            xc = poly[i, 0] + (y - yi) * (poly[j, 0] - poly[i, 0]) / (yj - yi)
            if x < xc:
                inside = not inside
        j = i
    return inside


def segments_intersect(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Proper intersection test between segment sets a (N, 2) and b (M, 2); returns (N, M) bools."""

    def cross(o, p, q):
        return (p[..., 0] - o[..., 0]) * (q[..., 1] - o[..., 1]) - (p[..., 1] - o[..., 1]) * (q[..., 0] - o[..., 0])

    A0, A1 = a0[:, None, :], a1[:, None, :]
    B0, B1 = b0[None, :, :], b1[None, :, :]
    d1 = cross(B0, B1, A0)
    d2 = cross(B0, B1, A1)
    d3 = cross(A0, A1, B0)
    d4 = cross(A0, A1, B1)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def polyline_self_intersections(poly: np.ndarray) -> list[tuple[int, int]]:
    """Index pairs of non-adjacent edges of a closed polyline that cross each other."""
    p0 = poly
    p1 = np.roll(poly, -1, axis=0)
    n = len(poly)
    hits = []
    for start in range(0, n, 512):
        stop = min(start + 512, n)
        m = segments_intersect(p0[start:stop], p1[start:stop], p0, p1)
        for i, j in zip(*np.nonzero(m)):
            i = int(i) + start
            j = int(j)
            if j > i + 1 and not (i == 0 and j == n - 1):
                hits.append((i, j))
    return hits
