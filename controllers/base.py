"""The base-controller interface: a 40 Hz map from (state estimate, scan) to (steering, speed)."""
from __future__ import annotations

from abc import ABC, abstractmethod

from envs.car import CarState, Scan

MAX_STEER = 0.4189
MAX_SPEED = 10.0


class Controller(ABC):
    """A classical racing controller. numpy (and numba): no ROS, no torch."""

    rate_hz: float = 40.0
    #: whether the controller follows the raceline (PP, MAP) or only reacts to the LiDAR (FTG)
    uses_raceline: bool = True

    def reset(self) -> None:
        """Forget internal state (Frenet hint, filters) before a new run."""

    @abstractmethod
    def compute(self, state: CarState, scan: Scan | None) -> tuple[float, float]:
        """Unclipped (steering angle [rad], speed [m/s])."""

    def __call__(self, state: CarState, scan: Scan | None = None) -> tuple[float, float]:
        """The command, clipped to the actuator limits (steering +-0.4189 rad, speed [0, 10] m/s)."""
        if not state.is_finite():
            raise ValueError(f"{type(self).__name__}: non-finite state estimate {state}")
        steer, speed = self.compute(state, scan)
        return min(max(float(steer), -MAX_STEER), MAX_STEER), min(max(float(speed), 0.0), MAX_SPEED)
