"""The ``Car`` port: the one interface that controllers, environments and runners talk to.

Implemented by the simulated car (``envs.sim.SimCar``: advancing time integrates physics) and by
the ROS 2 car (advancing time waits for the wall or ROS clock). Everything above this port runs
unchanged on both.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class CarState:
    """Estimated state as a state estimator publishes it: pose in the map frame, velocities in the car frame."""

    t: float
    x: float
    y: float
    yaw: float
    v_x: float
    v_y: float
    yaw_rate: float

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.x, self.y, self.yaw, self.v_x, self.v_y, self.yaw_rate))


@dataclass(frozen=True)
class Scan:
    """A planar LiDAR scan: ranges at angle_min + i * angle_increment in the car frame."""

    t: float
    ranges: np.ndarray
    angle_min: float
    angle_increment: float


class CarFault(RuntimeError):
    """The car cannot be driven safely right now (e.g. stale or non-finite state estimate).

    Raised by a car's ``state``/``send`` after it has commanded itself to a stop; the episode
    ends truncated (not a learning signal) and ``wait_ready`` blocks until the car is healthy.
    """


class Car(ABC):
    """What a controller or environment may do with a car.

    Optional capabilities, declared by every car (callers ask these, they never probe with ``hasattr``):

    * ``can_teleport``: the car can be seeded (:meth:`seed`), restarted on the start line (:meth:`reset`)
      and put anywhere (:meth:`place`): a simulator. Otherwise (a real car) these raise ``NotImplementedError``.
    * :meth:`halt_when`: a car that stops itself (a real car's watchdog) polls the condition and stops for
      good once it gives a reason; by default nothing happens (a simulator moves only when advanced).
    """

    #: Rear-axle-centre offset behind the pose reference point along the car's x axis [m].
    rear_axle_offset: float = 0.0
    #: Whether :meth:`seed`, :meth:`reset` and :meth:`place` work (a simulator); False for a real car.
    can_teleport: bool = False

    @abstractmethod
    def now(self) -> float:
        """Current time of the car's clock [s]."""

    @abstractmethod
    def state(self) -> CarState:
        """Latest state estimate with its timestamp."""

    @abstractmethod
    def scan(self) -> Scan | None:
        """Latest LiDAR scan, or None if the car has none yet."""

    @abstractmethod
    def send(self, steer: float, speed: float) -> None:
        """Command a steering angle [rad] and a speed [m/s]; held until the next command."""

    @abstractmethod
    def advance_to(self, t: float) -> None:
        """Return once the car's clock has reached ``t`` (simulate up to it, or wait for it)."""

    def wait_ready(self) -> None:
        """Block until the car can be driven again after a :class:`CarFault` (a simulator never faults)."""

    def seed(self, seed: int) -> None:
        """Seed the car's randomness (only where :attr:`can_teleport`)."""
        raise NotImplementedError(f"{type(self).__name__} cannot be seeded (can_teleport is False)")

    def reset(self, pose: tuple[float, float, float] | None = None, speed: float = 0.0) -> None:
        """Restart the car at ``pose`` (default: the start line) at ``speed`` (only where :attr:`can_teleport`)."""
        raise NotImplementedError(f"{type(self).__name__} cannot be restarted (can_teleport is False)")

    def place(self, pose: tuple[float, float, float], speed: float = 0.0) -> None:
        """Put the car at ``pose`` (x, y, yaw) at ``speed``; time goes on (only where :attr:`can_teleport`)."""
        raise NotImplementedError(f"{type(self).__name__} cannot be placed (can_teleport is False)")

    def halt_when(self, condition: Callable[[], str | None]) -> None:
        """Stop for good once ``condition()`` returns a reason, checked by the car itself (a real car's
        watchdog). The default does nothing: a car that moves only when advanced needs no such stop."""

    def stop(self) -> None:
        """Command a standstill with straight wheels."""
        self.send(0.0, 0.0)

    def rear_axle(self, st: CarState) -> tuple[float, float]:
        """Position of the rear-axle centre, used for boundary violations."""
        return (st.x - self.rear_axle_offset * np.cos(st.yaw), st.y - self.rear_axle_offset * np.sin(st.yaw))
