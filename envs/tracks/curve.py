"""Closed planar curves as periodic cubic splines in arc length, with a fast Frenet projection.

Used for the raceline (the Frenet reference of every controller and of the RL observation)
and for the centreline (from which the track boundaries are built).
"""
from __future__ import annotations

import numba
import numpy as np
from scipy.interpolate import CubicSpline

from envs.geometry import wrap_angle


def _close(xy: np.ndarray) -> np.ndarray:
    """Drop a repeated last point so that the polyline is implicitly closed."""
    if np.hypot(*(xy[-1] - xy[0])) < 1e-9:
        return xy[:-1]
    return xy


def _periodic_spline(xy: np.ndarray) -> tuple[CubicSpline, float]:
    xy = _close(np.asarray(xy, dtype=float))
    closed = np.vstack([xy, xy[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    if np.any(seg < 1e-9):
        raise ValueError("curve has repeated consecutive points")
    u = np.concatenate([[0.0], np.cumsum(seg)])
    return CubicSpline(u, closed, bc_type="periodic", axis=0), float(u[-1])


class ClosedCurve:
    """A closed curve x(s), y(s) parametrised by arc length s in [0, length).

    The input points are fitted with a periodic cubic spline, resampled at ``spacing`` and
    refitted, so that the spline parameter equals arc length to well below a millimetre.
    """

    def __init__(self, xy: np.ndarray, spacing: float = 0.1):
        spline, total = _periodic_spline(xy)
        # Re-parametrise by true arc length: integrate the speed of the chord-length spline.
        u_fine = np.linspace(0.0, total, max(int(total / spacing) * 8, 64) + 1)
        speed = np.linalg.norm(spline(u_fine, 1), axis=1)
        s_fine = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u_fine))])
        self.length = float(s_fine[-1])
        n = max(int(round(self.length / spacing)), 16)
        s_knots = np.linspace(0.0, self.length, n + 1)
        pts = spline(np.interp(s_knots, s_fine, u_fine))
        pts[-1] = pts[0]
        self._spline = CubicSpline(s_knots, pts, bc_type="periodic", axis=0)
        self.s_knots = s_knots
        self.points = pts[:-1].copy()
        # Coefficients in numba-friendly layout: coef[i, k, :] multiplies (s - s_i)^(3 - k).
        self.coef = np.ascontiguousarray(np.transpose(self._spline.c, (1, 0, 2)))
        self.spacing = self.length / n

    def position(self, s: np.ndarray | float) -> np.ndarray:
        return self._spline(np.mod(s, self.length))

    def tangent(self, s: np.ndarray | float) -> np.ndarray:
        d = self._spline(np.mod(s, self.length), 1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def heading(self, s: np.ndarray | float) -> np.ndarray:
        d = self._spline(np.mod(s, self.length), 1)
        return np.arctan2(d[..., 1], d[..., 0])

    def normal(self, s: np.ndarray | float) -> np.ndarray:
        """Unit normal pointing to the left of the driving direction."""
        t = self.tangent(s)
        return np.stack([-t[..., 1], t[..., 0]], axis=-1)

    def curvature(self, s: np.ndarray | float) -> np.ndarray:
        s = np.mod(s, self.length)
        d1, d2 = self._spline(s, 1), self._spline(s, 2)
        num = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        return num / np.linalg.norm(d1, axis=-1) ** 3

    def to_cartesian(self, s: np.ndarray | float, d: np.ndarray | float) -> np.ndarray:
        return self.position(s) + np.asarray(d)[..., None] * self.normal(s)

    def project(self, x: float, y: float, s_hint: float | None = None, window: float = 3.0) -> tuple[float, float]:
        """Orthogonal projection of (x, y): returns (s, d), d > 0 left of the curve.

        With ``s_hint`` (the previous tick's s) only ±``window`` metres around it are searched,
        which keeps the projection on the right leg of a hairpin; if that local result is far
        off (a teleport, a reset), it falls back to the global search.
        """
        return project_near(self.coef, self.s_knots, self.points, self.spacing, self.length, x, y,
                            -1.0 if s_hint is None else s_hint, window)

    def relative_heading(self, s: float, yaw: float) -> float:
        return float(wrap_angle(yaw - self.at(s)[2]))

    def at(self, s: float) -> tuple[float, float, float, float]:
        """(x, y, heading, curvature) at one s: the scalar fast path of the 40 Hz loop."""
        return _at(self.coef, self.s_knots, self.spacing, float(s) % self.length)


@numba.njit(cache=True, fastmath=True)
def _eval(coef: np.ndarray, i: int, u: float) -> tuple[float, float, float, float, float, float]:
    c = coef[i]
    px = ((c[0, 0] * u + c[1, 0]) * u + c[2, 0]) * u + c[3, 0]
    py = ((c[0, 1] * u + c[1, 1]) * u + c[2, 1]) * u + c[3, 1]
    dx = (3.0 * c[0, 0] * u + 2.0 * c[1, 0]) * u + c[2, 0]
    dy = (3.0 * c[0, 1] * u + 2.0 * c[1, 1]) * u + c[2, 1]
    ddx = 6.0 * c[0, 0] * u + 2.0 * c[1, 0]
    ddy = 6.0 * c[0, 1] * u + 2.0 * c[1, 1]
    return px, py, dx, dy, ddx, ddy


@numba.njit(cache=True, fastmath=True)
def _at(coef, knots, spacing, s):
    i = min(int(s / spacing), coef.shape[0] - 1)
    px, py, dx, dy, ddx, ddy = _eval(coef, i, s - knots[i])
    norm = np.sqrt(dx * dx + dy * dy)
    return px, py, np.arctan2(dy, dx), (dx * ddy - dy * ddx) / (norm * norm * norm)


@numba.njit(cache=True)
def project_near(coef, knots, points, spacing, length, x, y, s_hint, window):
    """``ClosedCurve.project`` (compiled, for callers in numba too): with a hint (``s_hint`` >= 0) the nearest knot
    within +-``window`` m of it, the global search if the result is farther than ``window`` from the curve; without
    one (``s_hint`` < 0) the global search."""
    n = points.shape[0]
    if s_hint < 0.0:
        return _project(coef, knots, points, x, y, 0, n, length)
    half = min(int(window / spacing) + 1, n // 2)
    i0 = int(s_hint / spacing) - half
    s, d = _project(coef, knots, points, x, y, i0, 2 * half + 1, length)
    if abs(d) > window:
        return _project(coef, knots, points, x, y, 0, n, length)
    return s, d


@numba.njit(cache=True)
def curve_at(coef, knots, spacing, length, s):
    """``ClosedCurve.at`` for callers in numba: (x, y, heading, curvature) at s, any s (wrapped onto the loop)."""
    return _at(coef, knots, spacing, s % length)


@numba.njit(cache=True, fastmath=True)
def _project(coef, knots, points, x, y, i0, count, length):
    n = points.shape[0]
    best_i = 0
    best = 1e30
    for k in range(count):
        i = (i0 + k) % n
        dx = points[i, 0] - x
        dy = points[i, 1] - y
        dd = dx * dx + dy * dy
        if dd < best:
            best = dd
            best_i = i
    # Newton on the two segments adjacent to the nearest knot; keep the closest result.
    out_s = 0.0
    out_d = 0.0
    best = 1e30
    for seg in (best_i - 1, best_i):
        i = seg % n
        h = knots[i + 1] - knots[i]
        u = 0.5 * h
        for _ in range(8):
            px, py, dx, dy, ddx, ddy = _eval(coef, i, u)
            ex = px - x
            ey = py - y
            g = ex * dx + ey * dy
            hess = dx * dx + dy * dy + ex * ddx + ey * ddy
            if hess <= 1e-12:
                break
            step = g / hess
            u -= step
            if u < 0.0:
                u = 0.0
            elif u > h:
                u = h
            if abs(step) < 1e-10:
                break
        px, py, dx, dy, _, _ = _eval(coef, i, u)
        ex = x - px
        ey = y - py
        dist = ex * ex + ey * ey
        if dist < best:
            best = dist
            norm = np.sqrt(dx * dx + dy * dy)
            out_d = (dx * ey - dy * ex) / norm
            out_s = knots[i] + u
    if out_s >= length:
        out_s -= length
    return out_s, out_d
