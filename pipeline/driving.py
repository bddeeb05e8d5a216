"""The 40 Hz driving loop shared by the entry points: controller -> car -> referee."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from controllers.base import Controller
from envs.car import Car
from envs.laps import Lap
from envs.monitor import RaceMonitor
from envs.tracks.track import Track


@dataclass
class Trace:
    """Per-tick log of a run (for figures) and the laps it completed."""

    laps: list[Lap] = field(default_factory=list)
    rows: list[tuple[float, float, float, float, float, float, bool, int]] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        """Columns t, x, y, v, s, d, inside, lap (index of the lap the tick belongs to)."""
        a = np.array(self.rows, dtype=float).reshape(-1, 8)
        return {k: a[:, i] for i, k in enumerate(("t", "x", "y", "v", "s", "d", "inside", "lap"))}


def drive(car: Car, controller: Controller, track: Track, until: Callable[[list[Lap]], bool], max_time: float,
          rate_hz: float = 40.0) -> Trace:
    """Drive until ``until(laps)`` is true or ``max_time`` of car time has passed."""
    controller.reset()
    monitor = RaceMonitor(car, track)
    trace = Trace()
    dt = 1.0 / rate_hz
    t_end = car.now() + max_time
    try:
        while car.now() < t_end:
            tick = monitor.update()
            st = tick.state
            trace.rows.append((st.t, st.x, st.y, st.v_x, tick.s, tick.d, tick.inside, len(trace.laps)))
            if tick.lap is not None:
                trace.laps.append(tick.lap)
                if until(trace.laps):
                    break
            car.send(*controller(st, car.scan()))
            car.advance_to(car.now() + dt)
    finally:
        car.stop()
    return trace
