"""Lap counting and timing on the raceline's s, with boundary-violation flags."""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class Lap:
    index: int
    t_start: float  # car clock [s]
    t_end: float
    wall_end: float  # wall-clock time.time() when the lap ended
    violations: int  # boundary violations (entries into "outside") during the lap
    max_speed: float
    standing_start: bool  # the first lap from standstill is not a flying lap
    filter_stops: int = 0  # heading-filter stops of the RL agent during the lap (each a recovery)
    agent_violations: int = 0  # the RL agent's violations (its terminals); ``violations`` counts every exit, recoveries' too

    @property
    def time(self) -> float:
        return self.t_end - self.t_start

    @property
    def clean(self) -> bool:
        """No boundary violation and no heading-filter stop: the lap the policy drove by itself."""
        return self.violations == 0 and self.filter_stops == 0

    def as_row(self) -> dict:
        d = asdict(self)
        d["lap_time"] = self.time
        d["clean"] = self.clean
        return d


class LapCounter:
    """Counts laps from the progress along the raceline.

    Progress is the unwrapped sum of s increments from the start line (s = 0), so the seam and
    small backward motions are handled; a lap ends each time progress passes a multiple of the
    track length. A car that starts behind the line drives an out-lap: timing starts when it
    first crosses the line.
    """

    def __init__(self, length: float, t: float, s: float, speed: float = 0.0):
        self.length = length
        self.laps: list[Lap] = []
        self._s = s
        # Progress measured from the start line; a car placed just behind it is at negative progress.
        self._progress = s if s < 0.5 * length else s - length
        self._t_start = t
        self._t = t
        self._violations = 0
        self._filter_stops = 0
        self._agent_violations = 0
        self._max_speed = 0.0
        self._outside = False
        self._standing = abs(speed) < 0.5
        self._next = 0.0 if self._progress < 0.0 else length  # progress at the next line crossing

    def update(self, t: float, s: float, inside: bool, speed: float) -> Lap | None:
        """Feed one tick; returns the Lap just completed, if any."""
        ds = (s - self._s + 0.5 * self.length) % self.length - 0.5 * self.length
        self._s = s
        t_prev, self._t = self._t, t
        self._progress += ds
        self._max_speed = max(self._max_speed, speed)
        if not inside and not self._outside:
            self._violations += 1
        self._outside = not inside
        if self._progress < self._next:
            return None
        # Crossing time interpolated inside the tick (ticks are 25 ms; lap-time spreads are ~50 ms).
        t_cross = t - (t - t_prev) * (self._progress - self._next) / ds if ds > 0 else t
        lap = None
        if self._next > 0.0:
            lap = Lap(len(self.laps), self._t_start, t_cross, time.time(), self._violations, self._max_speed, self._standing,
                      self._filter_stops, self._agent_violations)
            self.laps.append(lap)
        self._next += self.length
        self._t_start = t_cross
        self._violations = 1 if self._outside else 0
        self._filter_stops = 0
        self._agent_violations = 0
        self._max_speed = speed
        self._standing = abs(speed) < 0.5  # a lap started from (near) standstill is not a flying lap
        return lap

    def filter_stop(self) -> None:
        """The heading filter stopped the agent during the current lap: the lap is not clean."""
        self._filter_stops += 1

    def agent_violation(self) -> None:
        """The RL agent's step ended in a boundary violation (a terminal) during the current lap; a violation in
        the step that also completed a lap counts for the next one."""
        self._agent_violations += 1

    @property
    def progress(self) -> float:
        return self._progress


def lap_time_stats(times: list[float]) -> dict:
    """t_min, t_max, t_mean and the sample standard deviation sigma of some lap times (None where undefined)."""
    t = np.asarray(times, dtype=float)
    return {"t_min": float(t.min()) if len(t) else None, "t_max": float(t.max()) if len(t) else None,
            "t_mean": float(t.mean()) if len(t) else None, "sigma": float(t.std(ddof=1)) if len(t) > 1 else None}
