"""Raceline generation: minimum-curvature path inside the track and a g-g velocity profile.

The minimum-curvature problem is the classic one (Braghin et al.; Heilmeier et al.'s
trajectory-planning-helpers): shift every centreline point along its normal by alpha_i,
minimise the integral of squared curvature, keep alpha inside the track minus a margin.
We solve it with scipy's bounded least squares on the exact discrete curvature instead of
trajectory-planning-helpers: that package pins a quadprog release that does not import on
Python 3.11, adds an LGPL dependency, and its QP linearises curvature around the centreline,
which biases wide sections (on a circle it moves the line inward, towards more curvature).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares, lsq_linear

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


def min_curvature_offsets(center: ClosedCurve, w_right: np.ndarray, w_left: np.ndarray, margin: float) -> np.ndarray:
    """Lateral offsets alpha (left positive) at ``center.points`` that minimise the integral of curvature^2.

    The discrete curvature of three consecutive points (Menger curvature) times sqrt(ds) is the
    residual of a bounded nonlinear least-squares problem; each residual depends on three offsets,
    so the Jacobian is banded (three finite-difference evaluations per Jacobian).
    """
    n = len(center.points)
    c = center.points
    nrm = center.normal(center.s_knots[:-1])
    lo = -(w_right - margin)
    hi = w_left - margin
    if np.any(hi <= lo):
        i = int(np.argmin(hi - lo))
        raise ValueError(f"the track is {w_left[i] + w_right[i]:.2f} m wide near x={c[i, 0]:.2f}, y={c[i, 1]:.2f}, "
                         f"narrower than twice the raceline margin {margin} m (track.raceline_margin)")

    def residuals(alpha: np.ndarray) -> np.ndarray:
        p = c + alpha[:, None] * nrm
        a = p - np.roll(p, 1, axis=0)  # p_i - p_{i-1}
        b = np.roll(p, -1, axis=0) - p  # p_{i+1} - p_i
        la, lb = np.hypot(a[:, 0], a[:, 1]), np.hypot(b[:, 0], b[:, 1])
        lc = np.hypot(*(a + b).T)
        kappa = 2.0 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) / (la * lb * lc)
        return kappa * np.sqrt(0.5 * (la + lb))

    i = np.arange(n)
    band = sp.csr_matrix((np.tile([1.0, -2.0, 1.0], n), (np.repeat(i, 3), (np.repeat(i, 3) + np.tile([-1, 0, 1], n)) % n)),
                         shape=(n, n))
    # Warm start: the convex problem on second differences of the points (linear in alpha), which leans
    # towards the inside (shifted points bunch up there) but lands next to the exact optimum; the exact
    # problem from there takes tens of trust-region steps instead of thousands from the centreline.
    a = sp.vstack([band @ sp.diags(nrm[:, 0]), band @ sp.diags(nrm[:, 1])]).tocsr()
    x0 = lsq_linear(a, -np.concatenate([band @ c[:, 0], band @ c[:, 1]]), bounds=(lo, hi), lsmr_tol="auto").x
    inset = 0.1 * (hi - lo)  # off the bounds: the trust region barely moves a start that sits on one
    x0 = np.clip(x0, lo + inset, hi - inset)
    # Tolerances: relative 1e-5 on the offsets, 1e-6 on the cost: under 0.5 % of the planned lap time (2-4 s
    # on a 450 m circuit where the plain solve from the centreline took 20-70 s).
    return least_squares(residuals, x0, jac_sparsity=band != 0, bounds=(lo, hi), method="trf", xtol=1e-5, ftol=1e-6).x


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
    return _planned(ClosedCurve(path, spacing=spacing), lim)


def replan_speeds(rl: RacelineData, lim: VelocityLimits, spacing: float = 0.1) -> RacelineData:
    """The speed profile of ``lim`` along a raceline's own path (a file planned for another car).

    The path is the file's (a spline through its points), resampled at ``spacing`` as a generated
    raceline is; s starts at its first point; curvature, heading, vx and ax are recomputed.
    """
    return _planned(ClosedCurve(rl.xy, spacing=spacing), lim)


def _planned(line: ClosedCurve, lim: VelocityLimits) -> RacelineData:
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
