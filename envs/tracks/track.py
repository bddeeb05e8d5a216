"""A race track: centreline, boundaries as polygons, raceline with its Frenet frame."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs.fastmath import interp_periodic
from envs.geometry import first_crossing, point_in_polygon
from envs.tracks.curve import ClosedCurve
from envs.tracks.io import RacelineData, TrackFileError, read_centerline, read_raceline
from envs.tracks.raceline import BOUNDARY_MARGIN, PLANNING_MARGIN, VelocityLimits, generate_raceline

DATA_DIR = Path(__file__).parent / "data"
BUILTIN_TRACKS = ("c_track", "y_track")


@dataclass
class Raceline:
    """The reference line: a closed curve plus the planned speed profile along it."""

    curve: ClosedCurve
    s: np.ndarray
    vx: np.ndarray
    ax: np.ndarray

    @property
    def length(self) -> float:
        return self.curve.length

    def speed(self, s: float) -> float:
        """Planned speed at s (linear between the raceline's points, across the seam too)."""
        return interp_periodic(float(s), self.s, self.vx, self.length)

    def frenet(self, x: float, y: float, yaw: float, s_hint: float | None = None) -> tuple[float, float, float]:
        """(s, d, delta_psi) of a pose: progress, lateral offset (left > 0), heading error."""
        s, d = self.curve.project(x, y, s_hint)
        return s, d, self.curve.relative_heading(s, yaw)


class Track:
    """Centreline with widths, left/right boundary polygons and a raceline.

    Boundary violation (the paper's definition): the rear-axle centre outside the track polygon,
    i.e. inside neither or both of the two boundary polygons.
    """

    def __init__(self, name: str, centerline: np.ndarray, raceline: RacelineData, source: str = "<memory>"):
        self.name = name
        self.source = source
        self.centerline = _check_closed(centerline, source)
        self.center = ClosedCurve(self.centerline[:, :2], spacing=0.1)
        s_pts = np.unwrap([self.center.project(x, y)[0] for x, y in self.centerline[:, :2]], period=self.center.length)
        s_b = np.arange(0.0, self.center.length, 0.1)
        self.w_right = np.interp(s_b, s_pts - s_pts[0], self.centerline[:, 2], period=self.center.length)
        self.w_left = np.interp(s_b, s_pts - s_pts[0], self.centerline[:, 3], period=self.center.length)
        nrm = self.center.normal(s_b)
        pos = self.center.position(s_b)
        self.left = pos + self.w_left[:, None] * nrm
        self.right = pos - self.w_right[:, None] * nrm
        self._check_boundaries(self.center.curvature(s_b))
        self.raceline = Raceline(ClosedCurve(raceline.xy, spacing=0.05), raceline.s, raceline.vx, raceline.ax)
        self.start_pose = self._start_pose()
        self._boundaries_along_raceline()

    @property
    def length(self) -> float:
        """Lap length, measured along the raceline."""
        return self.raceline.length

    def contains(self, x: float, y: float) -> bool:
        return point_in_polygon(x, y, self.left) != point_in_polygon(x, y, self.right)

    def _boundaries_along_raceline(self) -> None:
        """Left/right boundary points abeam each raceline knot (through the centreline's normal)."""
        curve = self.raceline.curve
        s_c = np.array([self.center.project(x, y)[0] for x, y in curve.points])
        period = self.center.length
        s_b = np.arange(0.0, period, 0.1)
        wl = np.interp(s_c, s_b, self.w_left, period=period)
        wr = np.interp(s_c, s_b, self.w_right, period=period)
        pos, nrm = self.center.position(s_c), self.center.normal(s_c)
        self.left_along = np.vstack([pos + wl[:, None] * nrm, (pos + wl[:, None] * nrm)[:1]])
        self.right_along = np.vstack([pos - wr[:, None] * nrm, (pos - wr[:, None] * nrm)[:1]])

    def boundaries_at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Left and right boundary points (n, 2) abeam the raceline at arc lengths ``s``."""
        curve = self.raceline.curve
        u = np.mod(s, curve.length) / curve.spacing
        i = np.minimum(u.astype(int), len(curve.points) - 1)
        w = (u - i)[:, None]
        left = (1 - w) * self.left_along[i] + w * self.left_along[i + 1]
        right = (1 - w) * self.right_along[i] + w * self.right_along[i + 1]
        return left, right

    def walls(self, offset: float = 0.0) -> list[np.ndarray]:
        """Boundary polylines (closed) as LiDAR walls, optionally pushed outward by ``offset``."""
        if offset == 0.0:
            return [self.left, self.right]
        s_b = np.arange(0.0, self.center.length, 0.1)
        nrm = self.center.normal(s_b)
        pos = self.center.position(s_b)
        return [pos + (self.w_left + offset)[:, None] * nrm, pos - (self.w_right + offset)[:, None] * nrm]

    def _start_pose(self) -> tuple[float, float, float]:
        x, y = self.raceline.curve.position(0.0)
        return float(x), float(y), float(self.raceline.curve.heading(0.0))

    def _check_boundaries(self, kappa: np.ndarray) -> None:
        for side, poly, inner in (("left", self.left, self.w_left * kappa), ("right", self.right, -self.w_right * kappa)):
            # Wider than the turn radius on the inside of a curve: the offset line runs backwards.
            folded = np.nonzero(inner >= 1.0)[0]
            if len(folded):
                i = folded[0]
                raise TrackFileError(
                    f"{self.source}: the {side} boundary folds over itself near x={poly[i, 0]:.2f}, y={poly[i, 1]:.2f} "
                    f"(half-width {inner[i] / abs(kappa[i]):.2f} m > turn radius {1 / abs(kappa[i]):.2f} m)"
                )
            i, _ = first_crossing(poly, poly, True)
            if i >= 0:
                raise TrackFileError(
                    f"{self.source}: the {side} boundary intersects itself near x={poly[i, 0]:.2f}, y={poly[i, 1]:.2f} "
                    "(track too wide for its curvature, or the centreline crosses itself)"
                )
        i, _ = first_crossing(self.left, self.right, False)
        if i >= 0:
            raise TrackFileError(f"{self.source}: left and right boundaries cross near x={self.left[i, 0]:.2f}, y={self.left[i, 1]:.2f}")


def _check_closed(centerline: np.ndarray, source: str) -> np.ndarray:
    xy = centerline[:, :2]
    steps = np.hypot(*np.diff(xy, axis=0).T)
    if np.any(steps < 1e-9):
        raise TrackFileError(f"{source}: repeated consecutive centreline points (row {int(np.argmin(steps)) + 1})")
    gap = float(np.hypot(*(xy[-1] - xy[0])))
    if gap < 1e-9:
        return centerline[:-1]
    if gap > 5.0 * float(np.median(steps)):
        raise TrackFileError(
            f"{source}: the track does not close: last point is {gap:.2f} m from the first "
            f"(median point spacing {np.median(steps):.2f} m); the format expects a closed loop without a repeated last point"
        )
    return centerline


def load_track(name: str = "c_track", centerline: str | Path | None = None, raceline: str | Path | None = None,
               tires=None, raceline_margin: float = BOUNDARY_MARGIN, planning_margin: float = PLANNING_MARGIN) -> Track:
    """Load a built-in track by name, or a user's centreline (+ optional raceline) CSV files.

    Without a raceline file, a built-in track uses its shipped raceline for the tire preset
    (``tires.name``) if there is one; otherwise a minimum-curvature raceline is generated with the
    grip limit of ``tires`` (``tires.a_lat_max``), keeping ``raceline_margin`` from the boundaries.
    """
    if centerline is None:
        if name not in BUILTIN_TRACKS:
            raise TrackFileError(f"unknown built-in track {name!r}; available: {', '.join(BUILTIN_TRACKS)} (or give a centreline file)")
        centerline = DATA_DIR / name / "centerline.csv"
        shipped = DATA_DIR / name / f"raceline_{getattr(tires, 'name', 'turbo')}.csv"
        if raceline is None and shipped.is_file() and (planning_margin, raceline_margin) == (PLANNING_MARGIN, BOUNDARY_MARGIN):
            raceline = shipped
    centerline = Path(centerline)
    table = read_centerline(centerline)
    if raceline is not None:
        rl = read_raceline(raceline)
    else:
        a_lat = tires.a_lat_max if tires is not None else 6.0
        rl = generate_raceline(_check_closed(table, str(centerline)), VelocityLimits(a_lat_max=a_lat, margin=planning_margin),
                               margin=raceline_margin)
    track = Track(name, table, rl, source=str(centerline))
    if raceline is not None:
        _check_inside(track, rl, raceline)
    return track


def _check_inside(track: Track, rl: RacelineData, path: str | Path) -> None:
    """A raceline file's points must lie on the track (a raceline of another track, or shifted, would
    start every lap with a boundary violation)."""
    outside = [i for i, (x, y) in enumerate(rl.xy) if not track.contains(x, y)]
    if outside:
        i = outside[0]
        raise TrackFileError(f"{path}: {len(outside)} of {len(rl.x)} raceline points lie outside the track of "
                             f"{track.source} (first: point {i} at x={rl.x[i]:.2f}, y={rl.y[i]:.2f}); "
                             "is it the raceline of this track?")
