"""The referee of a run: Frenet progress, boundary violations and laps, tick by tick."""
from __future__ import annotations

from dataclasses import dataclass

from envs.car import Car, CarState
from envs.laps import Lap, LapCounter
from envs.tracks.track import Track


@dataclass(frozen=True)
class Tick:
    state: CarState
    s: float
    d: float
    dpsi: float
    inside: bool  # rear-axle centre inside the track polygon
    lap: Lap | None  # the lap completed at this tick, if any


class RaceMonitor:
    """Watches a car's state estimate on a track (as a real car's stack would: no ground truth)."""

    def __init__(self, car: Car, track: Track):
        self.car = car
        self.track = track
        st = car.state()
        self._s, _, _ = track.raceline.frenet(st.x, st.y, st.yaw)
        self.laps = LapCounter(track.length, st.t, self._s, st.v_x)

    def update(self) -> Tick:
        st = self.car.state()
        if not st.is_finite():
            raise ValueError(f"non-finite state estimate: {st}")
        s, d, dpsi = self.track.raceline.frenet(st.x, st.y, st.yaw, self._s)
        self._s = s
        inside = self.track.contains(*self.car.rear_axle(st))
        lap = self.laps.update(st.t, s, inside, st.v_x)
        return Tick(st, s, d, dpsi, inside, lap)
