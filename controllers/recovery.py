"""Yaw-rate feedback for the recovery: the controller that drives a car back after a terminal.

After a boundary violation or a heading-filter stop the car is often at speed, turned away from the raceline
and already rotating, and the recovery brakes it (to ``rl.recovery_speed_max``). Braking moves load off the
rear axle, and a turning car that loses rear grip spins: in recorded recoveries the yaw rate grew from ~1 to
~3.5 rad/s with the steering at full counter-lock, and the car crossed the track and left it on the other
side (BENCHMARKS.md, "Recovery after a terminal"). Pure pursuit and MAP steer on geometry alone and cannot see
this. What it cannot save: a car already sliding sideways when the recovery takes over (after a late heading-filter
stop) on a narrow track; in training runs the recoveries' violations did not drop measurably.

The wrapper adds the yaw-rate loop of a stability controller to any raceline controller's steering:
``delta - gain * (r - r_asked) * wheelbase / v_x``, where ``r_asked = v_x tan(delta) / wheelbase`` is the yaw
rate the steering asks for without slip. A car rotating faster than asked is counter-steered before the spin
builds; one rotating slower (understeer) gets more steering. Below ``v_min`` the car rolls without slip and
the loop is off. The speed law (cap, braking) stays with the recovery state machine (``rl_env.env``).
"""
from __future__ import annotations

import math

from controllers.base import Controller
from envs.car import CarState, Scan


class YawRateFeedback(Controller):
    """``inner``'s command with its steering corrected by the yaw-rate error (see the module docstring)."""

    def __init__(self, inner: Controller, wheelbase: float, gain: float, v_min: float = 1.0):
        if wheelbase <= 0 or gain < 0 or v_min <= 0:
            raise ValueError(f"YawRateFeedback: wheelbase {wheelbase} and v_min {v_min} must be > 0, gain {gain} >= 0")
        self.inner, self.wheelbase, self.gain, self.v_min = inner, wheelbase, gain, v_min
        self.uses_raceline = inner.uses_raceline
        self.rate_hz = inner.rate_hz

    def reset(self) -> None:
        self.inner.reset()

    def compute(self, state: CarState, scan: Scan | None) -> tuple[float, float]:
        steer, speed = self.inner.compute(state, scan)
        v = state.v_x
        if self.gain == 0.0 or v < self.v_min:
            return steer, speed
        r_asked = v * math.tan(steer) / self.wheelbase
        return steer - self.gain * (state.yaw_rate - r_asked) * self.wheelbase / v, speed
