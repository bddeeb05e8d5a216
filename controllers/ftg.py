"""Follow-the-Gap (FTG): the reactive, LiDAR-only base controller of F1TENTH racing stacks.

As ForzaETH run it on the real car: crop the scan to the front, smooth it, clip it, extend
disparities (a safety border at range jumps), put a speed-dependent safety bubble on the closest
obstacle, steer toward the largest gap and pick the speed from a few tiers by how sharply that
is. It knows nothing about the raceline or the map: only the scan and the speed.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from scipy.ndimage import minimum_filter1d

from controllers.base import Controller
from envs.car import CarState, Scan
from envs.sim.vehicle import VehicleParams
from envs.tracks.track import Track


@dataclass(frozen=True)
class FTGParams:
    """Names as in F1TENTH racing stacks (ForzaETH's FTG); defaults are the tuned values."""

    fov_crop_beams: int = 180  # beams dropped at each end of the scan (1080 over 270 deg -> the front 180 deg)
    smoothing_window: int = 3  # moving-average window [beams]
    max_range: float = 9.0  # ranges clipped to this [m]
    disparity_threshold: float = 0.5  # a range jump above this is a disparity [m] ...
    safety_border_beams: int = 40  # ... whose nearer range is extended over this many beams on the far side
    bubble_radius_max: float = 5.0  # safety bubble / gap threshold radius: min(max, track_width/2 + gain * v/v_max) [m]
    bubble_speed_gain: float = 3.0  # [m]
    track_width: float = 1.6  # approximate width of the track [m]
    v_max: float = 5.75  # speed of the fastest tier, v_max_ftg [m/s]
    speed_tiers: tuple[float, ...] = (0.3, 0.45, 0.8, 1.0)  # fractions of v_max, sharpest to straightest ...
    steer_thresholds_deg: tuple[float, ...] = (30.0, 10.0, 3.0)  # ... for |angle to the gap| above these [deg]
    max_steer: float = 0.4  # steering clip [rad]
    steer_rate_limit: float = 0.2  # rad per tick (40 Hz)

    def __post_init__(self) -> None:
        if len(self.speed_tiers) != len(self.steer_thresholds_deg) + 1:
            raise ValueError(f"FTG needs one more speed tier than steering thresholds, got {len(self.speed_tiers)} "
                             f"tiers and {len(self.steer_thresholds_deg)} thresholds")
        if list(self.steer_thresholds_deg) != sorted(self.steer_thresholds_deg, reverse=True):
            raise ValueError(f"FTG steer_thresholds_deg must be decreasing, got {self.steer_thresholds_deg}")
        if self.smoothing_window < 1 or self.safety_border_beams < 1 or self.fov_crop_beams < 0:
            raise ValueError("FTG smoothing_window and safety_border_beams must be >= 1, fov_crop_beams >= 0")
        # YAML gives lists; keep the dataclass hashable and immutable.
        object.__setattr__(self, "speed_tiers", tuple(float(t) for t in self.speed_tiers))
        object.__setattr__(self, "steer_thresholds_deg", tuple(float(t) for t in self.steer_thresholds_deg))


@dataclass(frozen=True)
class Gap:
    """The outcome of one scan: the processed ranges, their beam angles, the bubble and the chosen gap."""

    ranges: np.ndarray  # after smoothing, clipping, safety border and bubble [m]
    angles: np.ndarray  # beam angles in the car frame [rad]
    bubble: slice  # beams zeroed around the closest obstacle
    radius: float  # bubble radius = gap threshold [m]
    start: int  # the largest gap: beams start..stop-1 (empty if start == stop)
    stop: int

    @property
    def found(self) -> bool:
        return self.stop > self.start

    @property
    def best(self) -> int:
        """Index of the deepest beam of the gap; ties (ranges clipped at ``max_range``) go to the one
        nearest the middle of the gap, so that a long open stretch does not pull to one side."""
        r = self.ranges[self.start:self.stop]
        deepest = np.flatnonzero(r == r.max())
        return self.start + int(deepest[np.argmin(np.abs(deepest - 0.5 * (len(r) - 1)))])

    @property
    def target_angle(self) -> float:
        """Direction of the best point [rad], left positive."""
        return float(self.angles[self.best])


def preprocess(scan: Scan, p: FTGParams) -> tuple[np.ndarray, np.ndarray]:
    """Cropped, smoothed, clipped ranges and their angles.

    Invalid returns are repaired first: +inf (no return) is free space at ``max_range``; NaN and
    negative ranges (dropouts) take the value interpolated from the nearest valid beams. A scan
    without any valid beam in the field of view is an error: there is nothing to steer by.
    """
    r = np.asarray(scan.ranges, dtype=float)
    if r.ndim != 1:
        raise ValueError(f"FTG: scan ranges must be a 1-D array, got shape {r.shape}")
    c, w = p.fov_crop_beams, p.smoothing_window
    if len(r) < 2 * c + w + 1:
        raise ValueError(f"FTG: scan of {len(r)} beams is too short for fov_crop_beams={c} and smoothing_window={w}")
    if not scan.angle_increment > 0.0:
        raise ValueError(f"FTG: expected beams ordered right to left (angle_increment > 0), got {scan.angle_increment}")
    r = np.minimum(r[c:len(r) - c], p.max_range)  # also maps +inf to max_range
    valid = r >= 0.0  # False for NaN and negative ranges
    if not valid.all():
        if not valid.any():
            raise ValueError("FTG: no valid LiDAR range in the field of view (all NaN or negative)")
        idx = np.arange(len(r))
        r = np.interp(idx, idx[valid], r[valid])
    r = np.convolve(r, np.full(w, 1.0 / w), mode="valid")
    first = c + 0.5 * (w - 1)  # index in the full scan of the first smoothed beam's centre
    angles = scan.angle_min + scan.angle_increment * (first + np.arange(len(r)))
    return r, angles


def safety_border(r: np.ndarray, threshold: float, beams: int) -> np.ndarray:
    """Disparity extender: at every jump larger than ``threshold`` between neighbours, extend the
    nearer range over ``beams`` beams on the far side, so the car does not cut the obstacle's edge.
    Ranges are only ever shortened."""
    jump = np.diff(r)
    n = beams + 1
    # Near ranges at jumps up to the left (near side i, far side i+1 .. i+beams), spread rightward in index ...
    up = np.full(len(r), np.inf)
    i = np.nonzero(jump > threshold)[0]
    up[i] = r[i]
    to_left = minimum_filter1d(up, n, origin=(n - 1) // 2, mode="constant", cval=np.inf)
    # ... and at jumps up to the right (near side j, far side j-beams .. j-1), spread leftward in index.
    down = np.full(len(r), np.inf)
    j = np.nonzero(-jump > threshold)[0] + 1
    down[j] = r[j]
    to_right = minimum_filter1d(down, n, origin=-(n // 2), mode="constant", cval=np.inf)
    return np.minimum(r, np.minimum(to_left, to_right))


def bubble_radius(v: float, p: FTGParams) -> float:
    """Safety-bubble radius, also the gap threshold: grows with speed so the car looks further ahead."""
    return min(p.bubble_radius_max, 0.5 * p.track_width + p.bubble_speed_gain * max(v, 0.0) / p.v_max)


def find_gap(r: np.ndarray, angles: np.ndarray, radius: float, closest: int) -> Gap:
    """Zero the beams within ``radius`` of the closest point (beam ``closest``), then take the
    longest run of beams whose range exceeds ``radius``."""
    r = r.copy()
    half = np.arctan2(radius, max(r[closest], 1e-3))  # angular half-width of the bubble seen from the sensor
    lo = int(np.searchsorted(angles, angles[closest] - half, side="left"))
    hi = int(np.searchsorted(angles, angles[closest] + half, side="right"))
    r[lo:hi] = 0.0
    free = np.concatenate([[False], r > radius, [False]])
    edges = np.flatnonzero(np.diff(free.astype(np.int8)))
    starts, stops = edges[0::2], edges[1::2]
    if len(starts) == 0:
        return Gap(r, angles, slice(lo, hi), radius, 0, 0)
    best = int(np.argmax(stops - starts))
    return Gap(r, angles, slice(lo, hi), radius, int(starts[best]), int(stops[best]))


class FTG(Controller):
    """Follow-the-Gap: steer toward the deepest point of the largest gap, speed by tiers of the angle to it.

    The deepest point rather than ForzaETH's middle of the gap: in a corner the middle of the gap
    lags the corner's exit, while the deepest beam looks down it, so the car turns in earlier and
    holds higher tiers; on the built-in tracks it is ~0.3 s a lap faster at the same clean margin.
    The speed tiers use the unclipped angle to that point: after clipping to ``max_steer``
    (23 deg) the 30 deg tier of racing stacks could never be reached.
    """

    uses_raceline = False

    def __init__(self, params: FTGParams = FTGParams()):
        self.p = params
        self._thresholds = np.radians(params.steer_thresholds_deg)
        self.reset()

    def reset(self) -> None:
        self._steer = 0.0

    def gap(self, state: CarState, scan: Scan) -> Gap:
        """The gap analysis of one scan (exposed for tests and visualisation)."""
        p = self.p
        r, angles = preprocess(scan, p)
        # The closest point is looked up before the safety border, whose plateaus would move it
        # to the edge of the extension instead of the obstacle itself.
        closest = int(np.argmin(r))
        r = safety_border(r, p.disparity_threshold, p.safety_border_beams)
        return find_gap(r, angles, bubble_radius(state.v_x, p), closest)

    def speed(self, angle: float) -> float:
        """v_max times the tier of the first threshold that |angle| exceeds (the straightest tier if none)."""
        tier = int(np.count_nonzero(abs(angle) <= self._thresholds))
        return self.p.v_max * self.p.speed_tiers[tier]

    def compute(self, state: CarState, scan: Scan | None) -> tuple[float, float]:
        if scan is None:
            raise ValueError("FTG drives on the LiDAR alone and got no scan (is the car's LiDAR configured?)")
        g = self.gap(state, scan)
        if not g.found:  # everything within the bubble radius: stop rather than guess
            return self._steer, 0.0
        angle = g.target_angle
        lim = self.p.steer_rate_limit
        self._steer = float(np.clip(np.clip(angle, -self.p.max_steer, self.p.max_steer),
                                    self._steer - lim, self._steer + lim))
        return self._steer, self.speed(angle)


def build_ftg(cfg: Mapping[str, Any], track: Track, vehicle: VehicleParams, tires_name: str | None = None) -> FTG:
    """Registry builder: FTG from its config (``conf/controller/ftg.yaml``). The track, vehicle and
    tires are not used: FTG is reactive and its parameters are what a team sets on the car."""
    from controllers import _params  # here, not at the top: controllers/__init__ imports this module

    return FTG(_params(FTGParams, cfg))
