"""Raceline generation: minimum-curvature path inside the track and a g-g velocity profile.

The minimum-curvature problem is the classic one (Braghin et al.; Heilmeier et al.'s
trajectory-planning-helpers): shift every centreline point along its normal by alpha_i,
minimise the summed squared curvature, keep alpha inside the track minus a margin.
With curvature approximated by second differences of uniformly spaced points, this is a
bounded linear least-squares problem, which scipy's ``lsq_linear`` solves exactly. We use
that instead of trajectory-planning-helpers because the latter pins a quadprog release that
does not import on Python 3.11 and brings an LGPL dependency for ~30 lines of maths.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import lsq_linear

from envs.tracks.curve import ClosedCurve
from envs.tracks.io import RacelineData

PLANNING_MARGIN = 0.85  # fraction of the grip limit the speed profile plans with
BOUNDARY_MARGIN = 0.3  # m kept between the raceline and the boundaries (half car width + safety)


@dataclass(frozen=True)
class VelocityLimits:
    """Limits for the forward-backward speed profile.

    ``a_lat_max`` is the grip limit (mu * g * D), ``margin`` the planning fraction of it that a
    team plans with (they plan below the limit), ``a_accel``/``a_brake`` the car's limits.
    """

    a_lat_max: float
    a_accel: float = 7.5
    a_brake: float = 8.3
    v_max: float = 10.0
    margin: float = PLANNING_MARGIN


def min_curvature_offsets(center: ClosedCurve, w_right: np.ndarray, w_left: np.ndarray, margin: float,
                          iterations: int = 3) -> np.ndarray:
    """Lateral offsets alpha (left positive) at ``center.points`` that minimise curvature."""
    n = len(center.points)
    c = center.points
    nrm = center.normal(center.s_knots[:-1])
    lo = -(w_right - margin)
    hi = w_left - margin
    if np.any(hi <= lo):
        raise ValueError(f"track narrower than twice the margin {margin} m somewhere")
    diag = np.full(n, -2.0)
    D2 = sp.diags([np.ones(n - 1), diag, np.ones(n - 1)], [-1, 0, 1], format="lil")
    D2[0, n - 1] = 1.0
    D2[n - 1, 0] = 1.0
    D2 = D2.tocsr()
    alpha = np.zeros(n)
    weights = np.ones(n)
    for _ in range(iterations):
        # Weight each second difference by 1/ds^2 of the current solution, so that it is curvature.
        W = sp.diags(weights)
        A = sp.vstack([W @ D2 @ sp.diags(nrm[:, 0]), W @ D2 @ sp.diags(nrm[:, 1])]).tocsr()
        b = -np.concatenate([W @ (D2 @ c[:, 0]), W @ (D2 @ c[:, 1])])
        alpha = lsq_linear(A, b, bounds=(lo, hi), method="trf", tol=1e-10, lsmr_tol="auto").x
        p = c + alpha[:, None] * nrm
        ds = np.hypot(*(np.roll(p, -1, axis=0) - p).T)
        ds = 0.5 * (ds + np.roll(ds, 1))
        weights = (np.mean(ds) / ds) ** 2
    return alpha


def velocity_profile(kappa: np.ndarray, ds: float, lim: VelocityLimits) -> tuple[np.ndarray, np.ndarray]:
    """Forward-backward speed profile on a closed path with uniform spacing ``ds``.

    Lateral acceleration v^2 kappa and longitudinal acceleration share a friction ellipse
    (the g-g diagram) scaled by the planning margin. Returns (vx, ax).
    """
    a_lat = lim.a_lat_max * lim.margin
    a_acc = min(lim.a_accel, lim.a_lat_max) * lim.margin
    a_brk = min(lim.a_brake, lim.a_lat_max) * lim.margin
    k = np.maximum(np.abs(kappa), 1e-6)
    v = np.minimum(np.sqrt(a_lat / k), lim.v_max)
    n = len(v)

    def sweep(v: np.ndarray, a_lon: float, order: np.ndarray) -> np.ndarray:
        v = v.copy()
        for _ in range(2):  # twice around the loop: the profile is periodic
            for idx in range(n):
                i, j = order[idx], order[(idx + 1) % n]
                use = min((v[i] ** 2 * k[i] / a_lat) ** 2, 1.0)
                reach = np.sqrt(v[i] ** 2 + 2.0 * a_lon * np.sqrt(1.0 - use) * ds)
                v[j] = min(v[j], reach)
        return v

    v = sweep(v, a_acc, np.arange(n))
    v = sweep(v, a_brk, np.arange(n)[::-1])
    ax = (np.roll(v, -1) ** 2 - v**2) / (2.0 * ds)
    return v, ax


def generate_raceline(centerline: np.ndarray, lim: VelocityLimits, margin: float = BOUNDARY_MARGIN,
                      spacing: float = 0.1) -> RacelineData:
    """Raceline from a centreline table (x, y, w_right, w_left), starting at the first point."""
    center = ClosedCurve(centerline[:, :2], spacing=max(spacing * 2.0, center_spacing(centerline)))
    s_in = _param_of_points(center, centerline[:, :2])
    wr = np.interp(center.s_knots[:-1], s_in, centerline[:, 2], period=center.length)
    wl = np.interp(center.s_knots[:-1], s_in, centerline[:, 3], period=center.length)
    alpha = min_curvature_offsets(center, wr, wl, margin)
    path = center.points + alpha[:, None] * center.normal(center.s_knots[:-1])
    line = ClosedCurve(path, spacing=spacing)
    s = line.s_knots[:-1]
    kappa = line.curvature(s)
    vx, ax = velocity_profile(kappa, line.spacing, lim)
    xy = line.points
    return RacelineData(s=s, x=xy[:, 0], y=xy[:, 1], psi=np.mod(line.heading(s), 2 * np.pi), kappa=kappa, vx=vx, ax=ax)


def center_spacing(centerline: np.ndarray) -> float:
    """Resampling step for the optimisation: ~0.25 m on lab tracks, coarser on long circuits."""
    length = float(np.sum(np.hypot(*np.diff(np.vstack([centerline[:, :2], centerline[:1, :2]]), axis=0).T)))
    return float(np.clip(length / 400.0, 0.1, 1.0))


def _param_of_points(curve: ClosedCurve, xy: np.ndarray) -> np.ndarray:
    """Arc-length parameter of each input point on its own spline (monotone, starts at 0)."""
    s = np.array([curve.project(x, y)[0] for x, y in xy])
    s = np.unwrap(s, period=curve.length)
    return s - s[0]
