"""Small planar-geometry helpers shared by tracks, simulator and controllers."""
from __future__ import annotations

import numba
import numpy as np


def wrap_angle(a):
    """Wrap an angle (or array of angles) to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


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


@numba.njit(cache=True)
def first_crossing(a: np.ndarray, b: np.ndarray, same: bool) -> tuple[int, int]:
    """First pair (i, j) of crossing edges between closed polylines a and b, or (-1, -1).

    With ``same`` (a is b), adjacent edges, which share a vertex, are not counted.
    """
    n, m = a.shape[0], b.shape[0]
    for i in range(n):
        ax0, ay0 = a[i, 0], a[i, 1]
        ax1, ay1 = a[(i + 1) % n, 0], a[(i + 1) % n, 1]
        for j in range(i + 2 if same else 0, m):
            if same and i == 0 and j == m - 1:
                continue
            bx0, by0 = b[j, 0], b[j, 1]
            bx1, by1 = b[(j + 1) % m, 0], b[(j + 1) % m, 1]
            if max(ax0, ax1) < min(bx0, bx1) or max(bx0, bx1) < min(ax0, ax1):
                continue
            if max(ay0, ay1) < min(by0, by1) or max(by0, by1) < min(ay0, ay1):
                continue
            d1 = (bx1 - bx0) * (ay0 - by0) - (by1 - by0) * (ax0 - bx0)
            d2 = (bx1 - bx0) * (ay1 - by0) - (by1 - by0) * (ax1 - bx0)
            d3 = (ax1 - ax0) * (by0 - ay0) - (ay1 - ay0) * (bx0 - ax0)
            d4 = (ax1 - ax0) * (by1 - ay0) - (ay1 - ay0) * (bx1 - ax0)
            if d1 * d2 < 0.0 and d3 * d4 < 0.0:
                return i, j
    return -1, -1
