"""Pure Pursuit on the raceline, with the speed-dependent look-ahead of racing stacks.

The look-ahead geometry and the speed law are shared with MAP, which differs only in how it
turns the look-ahead point into a steering angle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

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
    wheelbase: float = 0.307


class PursuitBase(Controller):
    """Look-ahead point on the raceline plus the speed law; subclasses choose the steering law."""

    def __init__(self, raceline: Raceline, params: PursuitParams = PursuitParams()):
        self.raceline = raceline
        self.p = params
        self.reset()

    def reset(self) -> None:
        self._s: float | None = None
        self._steer = 0.0

    def lookahead(self, st: CarState) -> tuple[float, float, float, float]:
        """(s, d, eta, L): Frenet position, angle to the look-ahead point in the car frame, its distance."""
        p = self.p
        s, d = self.raceline.curve.project(st.x, st.y, self._s)
        self._s = s
        v = max(st.v_x, 0.0)
        L = min(max(p.lookahead_offset + p.lookahead_gain * v, p.lookahead_min, math.sqrt(2.0) * abs(d)), p.lookahead_max)
        tx, ty, _, _ = self.raceline.curve.at(s + L)
        c, sn = math.cos(st.yaw), math.sin(st.yaw)
        lx = c * (tx - st.x) + sn * (ty - st.y)
        ly = -sn * (tx - st.x) + c * (ty - st.y)
        return s, d, math.atan2(ly, lx), math.hypot(lx, ly)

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
        if abs(eta) > math.pi / 2:
            # The look-ahead point is behind the car (a spun car, a wrong-way start): sin(eta) is
            # near 0 there, and both steering laws would drive straight on, away from the raceline.
            # Turn towards it as tightly as the law turns for a point abeam at the minimum look-ahead.
            eta, L = math.copysign(math.pi / 2, eta), self.p.lookahead_min
        return self.rate_limited(self.steering(state, eta, L)), self.speed(state, s, d)


class PurePursuit(PursuitBase):
    """Geometric, no-slip steering: delta = atan(2 wheelbase sin(eta) / L)."""

    def steering(self, st: CarState, eta: float, L: float) -> float:
        return math.atan(2.0 * self.p.wheelbase * math.sin(eta) / L)
