"""Pure Pursuit on the raceline, with the speed-dependent look-ahead of racing stacks.

The look-ahead geometry and the speed law are shared with MAP, which differs only in how it
turns the look-ahead point into a steering angle. The speed law caps the raceline's planned speed
at what the pursuit arc to the look-ahead point allows (v^2 * 2 sin(eta) / L at most
``arc_accel_factor`` times the plan's own peak lateral acceleration): on the line the cap does not bind;
off the line, or turned away from it, the arc is tight and the car slows down to turn back within
a few metres instead of circling back at straight-line speed.

The law is one compiled function, :func:`pursuit_command` (numba), which the controllers call at 40 Hz and the
model-based safety filter (``rl_env.safety``) calls ~50 times per RL step in its rollouts: a tick of the same
law in Python cost ~100 us, so a 1.2 s rollout took ~5 ms, past the filter's budget on slower CPUs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from controllers.base import Controller
from controllers.map_lut import SteeringLUT, lut_steer
from envs.car import CarState, Scan
from envs.fastmath import interp_periodic
from envs.tracks.curve import curve_at, project_near
from envs.tracks.track import Raceline

PP_LAW, MAP_LAW = 0, 1  # steering laws of pursuit_command: no-slip geometry, or the MAP look-up table
# The kernels divide as numpy does (error_model="numpy": x / 0 is inf, as the law's numpy version gave), so that a
# degenerate look-ahead never raises in the 40 Hz loop. numba's cache tracks only the file of the function it
# caches: after editing a kernel these call in another file (envs/tracks/curve.py, map_lut.py, envs/fastmath.py,
# envs/sim/dynamics.py), delete the __pycache__/*.nbi and *.nbc files of this one and of rl_env/safety.py.
WINDOW = 3.0  # m: the Frenet projection searches this far around the last tick's s (ClosedCurve.project's default)
# a table for the PP law, which reads none (numba needs arrays of the right types)
_NO_LUT = (np.zeros(1), np.zeros(1), np.zeros((1, 1)), np.zeros(1, np.int64), 1.0)


@dataclass(frozen=True)
class PursuitParams:
    """Names as in F1TENTH racing stacks (ForzaETH's MAP/PP configs)."""

    lookahead_gain: float = 0.6  # m: L = offset + gain * v
    lookahead_offset: float = -0.165
    lookahead_min: float = 0.8
    lookahead_max: float = 5.0
    speed_lookahead_time: float = 0.25  # s: raceline speed taken this far ahead
    speed_scale: float = 1.0  # fraction of the raceline's planned speed
    lat_err_speed_gain: float = 0.5  # speed reduced by gain * |d| [1/m] ...
    curvy_kappa: float = 0.3  # ... where the raceline ahead curves more than this [1/m]
    steer_rate_limit: float = 0.4  # rad per tick (40 Hz)
    arc_accel_factor: float = 2.0  # speed capped where the pursuit arc asks for more than this x the plan's peak a_lat
    wheelbase: float = 0.307

    def vector(self, a_lat_plan: float) -> np.ndarray:
        """The parameters as :func:`pursuit_command` reads them (in the order of the P_* indices)."""
        return np.array([self.lookahead_gain, self.lookahead_offset, self.lookahead_min, self.lookahead_max,
                         self.speed_lookahead_time, self.speed_scale, self.lat_err_speed_gain, self.curvy_kappa,
                         self.steer_rate_limit, self.arc_accel_factor, self.wheelbase, a_lat_plan])


(P_GAIN, P_OFFSET, P_LMIN, P_LMAX, P_SPEED_LOOKAHEAD, P_SPEED_SCALE, P_LAT_ERR_GAIN, P_CURVY, P_STEER_RATE, P_ARC,
 P_WHEELBASE, P_A_LAT_PLAN) = range(12)


class PursuitBase(Controller):
    """Look-ahead point on the raceline plus the speed law; subclasses choose the steering law (``law``).

    State between ticks: ``_s``, the last Frenet s (the projection's hint), and ``_steer``, the last steering (the
    rate limit's reference). ``kernel_args`` holds what :func:`pursuit_command` reads besides them.
    """

    law: int = PP_LAW

    def __init__(self, raceline: Raceline, params: PursuitParams = PursuitParams(), lut: SteeringLUT | None = None):
        self.raceline = raceline
        self.p = params
        # The plan's peak lateral acceleration: the grip the raceline's planner allowed on this track.
        self.a_lat_plan = float(np.max(raceline.vx**2 * np.abs(raceline.curve.curvature(raceline.s))))
        c = raceline.curve
        self.kernel_args = ((c.coef, c.s_knots, c.points, c.spacing, c.length,
                             np.ascontiguousarray(raceline.s, dtype=float), np.ascontiguousarray(raceline.vx, dtype=float)),
                            params.vector(self.a_lat_plan), self.law, lut.kernel_args if lut is not None else _NO_LUT)
        self.reset()

    def reset(self) -> None:
        self._s: float | None = None
        self._steer = 0.0

    def compute(self, state: CarState, scan: Scan | None) -> tuple[float, float]:
        steer, speed, self._s, self._steer = pursuit_command(
            *self.kernel_args, float(state.x), float(state.y), float(state.yaw), float(state.v_x),
            -1.0 if self._s is None else self._s, self._steer)
        return steer, speed

    def steering(self, eta: float, L: float, v_x: float) -> float:
        """The steering law alone: the angle for a look-ahead point at (eta, L) at the car's speed ``v_x``."""
        _, p, law, lut = self.kernel_args
        return steering_law(p, law, lut, eta, L, v_x)


class PurePursuit(PursuitBase):
    """Geometric, no-slip steering: delta = atan(2 wheelbase sin(eta) / L)."""

    law = PP_LAW


@numba.njit(cache=True, error_model="numpy")
def steering_law(p: np.ndarray, law: int, lut: tuple, eta: float, L: float, v_x: float) -> float:
    """PP: atan(2 wheelbase sin(eta) / L). MAP: the table's steering for the lateral acceleration 2 v^2 sin(eta) / L
    at the car's speed; below the table's lowest speed the model is kinematic (steering depends on the curvature
    2 sin(eta) / L alone), so the lowest row with the request at that speed is exact."""
    if law == PP_LAW:
        return math.atan(2.0 * p[P_WHEELBASE] * math.sin(eta) / L)
    speeds = lut[0]
    v = min(max(v_x, speeds[0]), speeds[speeds.shape[0] - 1])
    return lut_steer(lut[0], lut[1], lut[2], lut[3], lut[4], v, 2.0 * v * v * np.sin(eta) / L)


@numba.njit(cache=True, error_model="numpy")
def lookahead_distance(p: np.ndarray, v: float, d: float) -> float:
    """L = offset + gain * v within [min, max], and at least sqrt(2) |d|: a point ahead of a car off the line."""
    return min(max(p[P_OFFSET] + p[P_GAIN] * v, p[P_LMIN], math.sqrt(2.0) * abs(d)), p[P_LMAX])


@numba.njit(cache=True, error_model="numpy")
def aim(rl: tuple, x: float, y: float, yaw: float, s_target: float) -> tuple[float, float]:
    """(eta, distance) of the raceline point at ``s_target`` in the car frame."""
    tx, ty, _, _ = curve_at(rl[0], rl[1], rl[3], rl[4], s_target)
    c, sn = math.cos(yaw), math.sin(yaw)
    lx = c * (tx - x) + sn * (ty - y)
    ly = -sn * (tx - x) + c * (ty - y)
    return math.atan2(ly, lx), math.hypot(lx, ly)


@numba.njit(cache=True, error_model="numpy")
def pursuit_command(rl: tuple, p: np.ndarray, law: int, lut: tuple, x: float, y: float, yaw: float, v_x: float,
                    s_hint: float, steer_prev: float) -> tuple[float, float, float, float]:
    """One tick of the pursuit law: (steering, speed) unclipped, and the new (s, steering) state.

    ``rl``: the raceline (spline coefficients, knots, points, spacing, length, planned s and speeds); ``p``:
    ``PursuitParams.vector``; ``s_hint`` < 0: no hint (a global projection); ``steer_prev``: the last steering.
    """
    coef, knots, points, spacing, length, rl_s, rl_vx = rl
    s, d = project_near(coef, knots, points, spacing, length, x, y, s_hint, WINDOW)
    eta, L = aim(rl, x, y, yaw, s + lookahead_distance(p, max(v_x, 0.0), d))
    # the speed law: the plan a little ahead, slower when off the line into a curve
    s_ahead = s + max(v_x, 0.0) * p[P_SPEED_LOOKAHEAD]
    v = interp_periodic(s_ahead, rl_s, rl_vx, length) * p[P_SPEED_SCALE]
    if abs(curve_at(coef, knots, spacing, length, s_ahead)[3]) > p[P_CURVY]:
        v *= max(1.0 - p[P_LAT_ERR_GAIN] * abs(d), 0.5)
    if abs(eta) > math.pi / 2:
        # The look-ahead point is behind the car (a spun car, a wrong-way start): sin(eta) is
        # near 0 there, and both steering laws would drive straight on, away from the raceline.
        # Turn towards it as tightly as the law turns for a point abeam at the minimum look-ahead.
        eta, L = math.copysign(math.pi / 2, eta), p[P_LMIN]
        arc_eta, arc_L = eta, L
    else:
        # The arc to the point the car aims at at the commanded speed, not the current one: the
        # current speed's look-ahead shrinks as the car slows, the arc tightens, and the cap would stall it.
        arc_eta, arc_L = aim(rl, x, y, yaw, s + lookahead_distance(p, v, d))
    lim = p[P_STEER_RATE]
    steer = min(max(steering_law(p, law, lut, eta, L, v_x), steer_prev - lim), steer_prev + lim)
    # the speed cap: the arc to the point (curvature 2 sin(eta) / L) asks for at most arc_accel_factor x the plan's
    # peak lateral acceleration
    v_arc = math.sqrt(p[P_ARC] * p[P_A_LAT_PLAN] * arc_L / max(2.0 * abs(math.sin(arc_eta)), 1e-6))
    return steer, min(v, v_arc), s, steer
