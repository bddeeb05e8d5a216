"""Pure Pursuit on the raceline, with the speed-dependent look-ahead of racing stacks.

The look-ahead geometry and the speed law are shared with MAP, which differs only in how it
turns the look-ahead point into a steering angle. The speed law caps the raceline's planned speed
at what the pursuit arc to the look-ahead point allows (v^2 * 2 sin(eta) / L at most
``arc_accel_factor`` times the plan's own peak lateral acceleration): on the line the cap does not bind;
off the line, or turned away from it, the arc is tight and the car slows down to turn back within
a few metres instead of circling back at straight-line speed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.base import Controller
from envs.car import CarState, Scan
from envs.tracks.track import Raceline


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


class PursuitBase(Controller):
    """Look-ahead point on the raceline plus the speed law; subclasses choose the steering law."""

    def __init__(self, raceline: Raceline, params: PursuitParams = PursuitParams()):
        self.raceline = raceline
        self.p = params
        # The plan's peak lateral acceleration: the grip the raceline's planner allowed on this track.
        self.a_lat_plan = float(np.max(raceline.vx**2 * np.abs(raceline.curve.curvature(raceline.s))))
        self.reset()

    def reset(self) -> None:
        self._s: float | None = None
        self._steer = 0.0

    def lookahead(self, st: CarState) -> tuple[float, float, float, float]:
        """(s, d, eta, L): Frenet position, angle to the look-ahead point in the car frame, its distance."""
        s, d = self.raceline.curve.project(st.x, st.y, self._s)
        self._s = s
        return (s, d, *self.aim(st, s + self.lookahead_distance(max(st.v_x, 0.0), d)))

    def lookahead_distance(self, v: float, d: float) -> float:
        """L = offset + gain * v within [min, max], and at least sqrt(2) |d|: a point ahead of a car off the line."""
        p = self.p
        return min(max(p.lookahead_offset + p.lookahead_gain * v, p.lookahead_min, math.sqrt(2.0) * abs(d)), p.lookahead_max)

    def aim(self, st: CarState, s_target: float) -> tuple[float, float]:
        """(eta, distance) of the raceline point at ``s_target`` in the car frame."""
        tx, ty, _, _ = self.raceline.curve.at(s_target)
        c, sn = math.cos(st.yaw), math.sin(st.yaw)
        lx = c * (tx - st.x) + sn * (ty - st.y)
        ly = -sn * (tx - st.x) + c * (ty - st.y)
        return math.atan2(ly, lx), math.hypot(lx, ly)

    def speed(self, st: CarState, s: float, d: float) -> float:
        p = self.p
        s_ahead = s + max(st.v_x, 0.0) * p.speed_lookahead_time
        v = self.raceline.speed(s_ahead) * p.speed_scale
        kappa = abs(self.raceline.curve.at(s_ahead)[3])
        if kappa > p.curvy_kappa:
            v *= max(1.0 - p.lat_err_speed_gain * abs(d), 0.5)
        return v

    def rate_limited(self, steer: float) -> float:
        lim = self.p.steer_rate_limit
        self._steer = min(max(steer, self._steer - lim), self._steer + lim)
        return self._steer

    def steering(self, st: CarState, eta: float, L: float) -> float:
        raise NotImplementedError

    def compute(self, state: CarState, scan: Scan | None) -> tuple[float, float]:
        s, d, eta, L = self.lookahead(state)
        v = self.speed(state, s, d)
        if abs(eta) > math.pi / 2:
            # The look-ahead point is behind the car (a spun car, a wrong-way start): sin(eta) is
            # near 0 there, and both steering laws would drive straight on, away from the raceline.
            # Turn towards it as tightly as the law turns for a point abeam at the minimum look-ahead.
            eta, L = math.copysign(math.pi / 2, eta), self.p.lookahead_min
            arc = eta, L
        else:
            # The arc to the point the car aims at at the commanded speed, not the current one: the
            # current speed's look-ahead shrinks as the car slows, the arc tightens, and the cap would stall it.
            arc = self.aim(state, s + self.lookahead_distance(v, d))
        return self.rate_limited(self.steering(state, eta, L)), min(v, self.arc_speed(*arc))

    def arc_speed(self, eta: float, L: float) -> float:
        """The fastest speed at which the arc to a point at (eta, L) (curvature 2 sin(eta) / L) asks for at most
        arc_accel_factor x the plan's peak lateral acceleration."""
        return math.sqrt(self.p.arc_accel_factor * self.a_lat_plan * L / max(2.0 * abs(math.sin(eta)), 1e-6))


class PurePursuit(PursuitBase):
    """Geometric, no-slip steering: delta = atan(2 wheelbase sin(eta) / L)."""

    def steering(self, st: CarState, eta: float, L: float) -> float:
        return math.atan(2.0 * self.p.wheelbase * math.sin(eta) / L)
