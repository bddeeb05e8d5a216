"""A race track: centreline, boundaries as polygons, raceline with its Frenet frame.

Centrelines from maps are taken as they come: a noisy one is smoothed, and where a half-width
reaches the turn radius on the inside of a turn (the offset boundary would fold) it is clipped
locally, with a warning; only boundaries that really cross are refused.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from envs.fastmath import interp_periodic
from envs.geometry import first_crossing, point_in_polygon
from envs.tracks.curve import ClosedCurve
from envs.tracks.io import RacelineData, TrackFileError, TrackWarning, read_centerline, read_raceline, repeats_first
from envs.tracks.raceline import BOUNDARY_MARGIN, PLANNING_MARGIN, VelocityLimits, generate_raceline, replan_speeds

DATA_DIR = Path(__file__).parent / "data"
BUILTIN_TRACKS = ("c_track", "y_track")
RACELINE_SPEEDS = ("replan", "file")  # track.raceline_speeds: re-plan a raceline file's speeds for the tires, or keep them
DEFAULT_A_LAT = 6.0  # m/s^2, grip limit planned with when no tires are given
GRID = 0.1  # m, spacing of the boundary polylines and width arrays
CLIP_RATIO = 0.95  # an inner half-width is clipped to this fraction of the turn radius (the built-ins reach 0.943)
MAX_FOLD = 1.25  # a half-width above this multiple of the turn radius is refused: too wide for the curvature
MIN_WIDTH = 0.5  # m, narrowest total width a clip may leave (the car is ~0.3 m wide)
CLIP_SPREAD = 1.0  # m, a clip is widened and averaged over this length, so that the wall stays smooth
SMOOTHING = 0.5  # m, sigma of the bias-corrected Gaussian that smooths a noisy centreline
NOISE_RATIO = 1.5  # smoothed when its RMS curvature is this many times that of the smoothed line
SPEED_TOLERANCE = 0.02  # a raceline file's speeds may exceed the re-planned ones by this fraction unreported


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
    i.e. inside neither or both of the two boundary polygons. ``table`` is the centreline as the
    track uses it (smoothed, widths clipped; the input table where nothing changed): plan on it.
    Without ``raceline`` the track has none until :meth:`set_raceline` (``load_track`` plans it on ``table``).
    """

    def __init__(self, name: str, centerline: np.ndarray, raceline: RacelineData | None = None, source: str = "<memory>"):
        self.name = name
        self.source = source
        self.centerline, notes = _smooth_if_noisy(_check_closed(centerline, source), source)
        self.center = ClosedCurve(self.centerline[:, :2], spacing=GRID)
        s_pts = np.unwrap([self.center.project(x, y)[0] for x, y in self.centerline[:, :2]], period=self.center.length)
        s_b = np.arange(0.0, self.center.length, GRID)
        w_right = np.interp(s_b, s_pts - s_pts[0], self.centerline[:, 2], period=self.center.length)
        w_left = np.interp(s_b, s_pts - s_pts[0], self.centerline[:, 3], period=self.center.length)
        nrm = self.center.normal(s_b)
        pos = self.center.position(s_b)
        self.w_left, self.w_right = self._clip_folds(pos, self.center.curvature(s_b), w_left, w_right, notes)
        self.left = pos + self.w_left[:, None] * nrm
        self.right = pos - self.w_right[:, None] * nrm
        self._check_crossings()
        for note in notes:  # only once the track is accepted
            warnings.warn(note, TrackWarning, stacklevel=2)
        clipped = np.any(self.w_left != w_left) or np.any(self.w_right != w_right)
        self.table = np.column_stack([pos, self.w_right, self.w_left]) if clipped else self.centerline
        if raceline is not None:
            self.set_raceline(raceline)

    def set_raceline(self, raceline: RacelineData) -> None:
        """Use ``raceline`` as the reference line: the start pose and the boundaries abeam it follow it."""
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
        s_b = np.arange(0.0, period, GRID)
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
        s_b = np.arange(0.0, self.center.length, GRID)
        nrm = self.center.normal(s_b)
        pos = self.center.position(s_b)
        return [pos + (self.w_left + offset)[:, None] * nrm, pos - (self.w_right + offset)[:, None] * nrm]

    def _start_pose(self) -> tuple[float, float, float]:
        x, y = self.raceline.curve.position(0.0)
        return float(x), float(y), float(self.raceline.curve.heading(0.0))

    def _clip_folds(self, pos: np.ndarray, kappa: np.ndarray, w_left: np.ndarray, w_right: np.ndarray,
                    notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """Half-widths clipped to CLIP_RATIO of the turn radius on the inside of turns (a note per side clipped).

        An inner offset wider than the turn radius runs backwards (the wall would fold). A map-derived
        centreline dips a few cm under the half-width in tight turns, which is clipped; a half-width
        above MAX_FOLD times the radius, or a clip leaving less than MIN_WIDTH, is refused.
        """
        sides = (("left", w_left, kappa), ("right", w_right, -kappa))  # inward curvature > 0: that side is the inside
        for side, w, k_in in sides:
            ratio = w * k_in
            i = int(np.argmax(ratio))
            if ratio[i] > MAX_FOLD:
                raise TrackFileError(
                    f"{self.source}: the {side} boundary folds over itself near x={pos[i, 0]:.2f}, y={pos[i, 1]:.2f}: "
                    f"half-width {w[i]:.2f} m is {ratio[i]:.2f} x the turn radius {1 / k_in[i]:.2f} m; the track is too wide "
                    f"for its curvature there (up to {MAX_FOLD:.2f} x is clipped locally, with a warning)"
                )
        cuts = [_fold_cut(w, k_in) for _, w, k_in in sides]
        narrow = np.nonzero((cuts[0] + cuts[1] > 0) & (w_left + w_right - cuts[0] - cuts[1] < MIN_WIDTH))[0]
        if len(narrow):
            i = narrow[0]
            raise TrackFileError(
                f"{self.source}: clipping the half-widths to {CLIP_RATIO:.0%} of the turn radius leaves the track "
                f"{w_left[i] + w_right[i] - cuts[0][i] - cuts[1][i]:.2f} m wide near x={pos[i, 0]:.2f}, y={pos[i, 1]:.2f}, "
                f"under the {MIN_WIDTH} m a car needs; the turn is too tight for the track's half-widths there"
            )
        notes += [_clip_message(self.source, side, pos, w, k_in, cut) for (side, w, k_in), cut in zip(sides, cuts) if cut.any()]
        return w_left - cuts[0], w_right - cuts[1]

    def _check_crossings(self) -> None:
        for side, poly in (("left", self.left), ("right", self.right)):
            i, _ = first_crossing(poly, poly, True)
            if i >= 0:
                raise TrackFileError(
                    f"{self.source}: the {side} boundary intersects itself near x={poly[i, 0]:.2f}, y={poly[i, 1]:.2f} "
                    "(two parts of the track overlap, or the centreline crosses itself)"
                )
        i, _ = first_crossing(self.left, self.right, False)
        if i >= 0:
            raise TrackFileError(f"{self.source}: left and right boundaries cross near x={self.left[i, 0]:.2f}, y={self.left[i, 1]:.2f}")


def _fold_cut(w: np.ndarray, k_in: np.ndarray) -> np.ndarray:
    """How much to take off a half-width (m) at each grid point: where w * k_in exceeds CLIP_RATIO, down to
    CLIP_RATIO / k_in, spread over CLIP_SPREAD (a running max, then a running mean: never less than needed)."""
    cut = np.where(w * k_in > CLIP_RATIO, w - CLIP_RATIO / np.maximum(k_in, 1e-9), 0.0)
    if not cut.any():
        return cut
    m = int(round(CLIP_SPREAD / GRID)) | 1
    wide = maximum_filter1d(cut, m, mode="wrap")
    return np.convolve(np.concatenate([wide[-(m // 2):], wide, wide[:m // 2]]), np.ones(m) / m, mode="valid")


def _clip_message(source: str, side: str, pos: np.ndarray, w: np.ndarray, k_in: np.ndarray, cut: np.ndarray) -> str:
    on = cut > 0
    turns = max(int(np.sum(on & ~np.roll(on, 1))), 1)
    i, j = int(np.argmax(cut)), int(np.argmax(w * k_in))
    fold = ", the boundary would fold over itself" if w[j] * k_in[j] >= 1.0 else ""
    return (f"{source}: {side} half-width clipped to {CLIP_RATIO:.0%} of the turn radius on the inside of {turns} "
            f"turn{'s' if turns > 1 else ''} (half-width {w[j]:.2f} m, turn radius down to {1 / k_in[j]:.2f} m{fold}): "
            f"by up to {100 * cut[i]:.1f} cm near x={pos[i, 0]:.2f}, y={pos[i, 1]:.2f}, over {GRID * np.sum(on):.1f} m of track")


def _smooth_if_noisy(table: np.ndarray, source: str) -> tuple[np.ndarray, list[str]]:
    """The centreline, smoothed if its curvature is mostly noise (a map-derived line with cm scatter on fine
    points), and the note saying so.

    The closed polyline is resampled at GRID and filtered with a Gaussian of sigma SMOOTHING, bias-corrected
    (twicing: 2 G - G G), which keeps a 1 m radius within 1.5 %; widths are resampled with it. Clean lines
    (the curvature RMS within NOISE_RATIO of the smoothed one's, as for coarse points) are returned as given.
    """
    closed = np.vstack([table, table[:1]])
    s_in = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(closed[:, :2], axis=0).T))])
    n = max(int(round(s_in[-1] / GRID)), 16)
    s = np.linspace(0.0, s_in[-1], n, endpoint=False)
    resampled = np.column_stack([np.interp(s, s_in, closed[:, c]) for c in range(4)])
    sigma = SMOOTHING / (s_in[-1] / n)
    once = gaussian_filter1d(resampled[:, :2], sigma, axis=0, mode="wrap")
    smooth = 2.0 * once - gaussian_filter1d(once, sigma, axis=0, mode="wrap")
    k_raw, k_smooth = _rms_curvature(table[:, :2]), _rms_curvature(smooth)
    if k_raw <= NOISE_RATIO * k_smooth:
        return table, []
    moved = np.hypot(*(smooth - resampled[:, :2]).T)
    note = (f"{source}: the centreline is noisy (curvature RMS {k_raw:.2f} 1/m, {k_smooth:.2f} 1/m smoothed): "
            f"smoothed over ~{2 * SMOOTHING:g} m, points moved by up to {100 * moved.max():.1f} cm "
            f"(RMS {100 * np.sqrt(np.mean(moved**2)):.1f} cm)")
    return np.column_stack([smooth, resampled[:, 2:]]), [note]


def _rms_curvature(xy: np.ndarray) -> float:
    curve = ClosedCurve(xy, spacing=GRID)
    return float(np.sqrt(np.mean(curve.curvature(curve.s_knots[:-1]) ** 2)))


def _check_closed(centerline: np.ndarray, source: str) -> np.ndarray:
    xy = centerline[:, :2]
    steps = np.hypot(*np.diff(xy, axis=0).T)
    if np.any(steps < 1e-9):
        raise TrackFileError(f"{source}: repeated consecutive centreline points (row {int(np.argmin(steps)) + 1})")
    if repeats_first(xy):
        return centerline[:-1]
    gap = float(np.hypot(*(xy[-1] - xy[0])))
    if gap > 5.0 * float(np.median(steps)):
        raise TrackFileError(
            f"{source}: the track does not close: last point is {gap:.2f} m from the first "
            f"(median point spacing {np.median(steps):.2f} m); the format expects a closed loop "
            "(the first point may be repeated at the end)"
        )
    return centerline


def load_track(name: str = "c_track", centerline: str | Path | np.ndarray | None = None, raceline: str | Path | None = None,
               tires=None, raceline_margin: float = BOUNDARY_MARGIN, planning_margin: float = PLANNING_MARGIN,
               raceline_speeds: str = "replan") -> Track:
    """Load a built-in track by name, or a user's centreline (+ optional raceline) CSV files, or a
    centreline table (x, y, w_right, w_left) such as a generated circuit's.

    Without a raceline file, a built-in track uses its shipped raceline for the tire preset
    (``tires.name``) if there is one; otherwise a minimum-curvature raceline is generated with the
    grip limit of ``tires`` (``tires.a_lat_max``), keeping ``raceline_margin`` from the boundaries.
    A raceline file's path is used as given; with ``raceline_speeds="replan"`` its speed profile is
    re-planned for ``tires`` and ``planning_margin`` (a warning says where the file's speeds exceeded
    it), with ``"file"`` its speeds are kept. A shipped raceline planned for these tires is kept as it is.
    """
    if raceline_speeds not in RACELINE_SPEEDS:
        raise ValueError(f"raceline_speeds={raceline_speeds!r}: must be one of {', '.join(RACELINE_SPEEDS)}")
    planned_for_tires = False
    if centerline is None:
        if name not in BUILTIN_TRACKS:
            raise TrackFileError(f"unknown built-in track {name!r}; available: {', '.join(BUILTIN_TRACKS)} (or give a centreline file)")
        centerline = DATA_DIR / name / "centerline.csv"
        shipped = DATA_DIR / name / f"raceline_{getattr(tires, 'name', 'turbo')}.csv"
        if raceline is None and shipped.is_file() and (planning_margin, raceline_margin) == (PLANNING_MARGIN, BOUNDARY_MARGIN):
            raceline = shipped
            planned_for_tires = _preset_grip(tires)
    if isinstance(centerline, np.ndarray):  # a generated circuit (envs.tracks.generate)
        table, source = centerline, f"<{name}>"
    else:
        table, source = read_centerline(centerline), str(centerline)
    track = Track(name, table, source=source)
    lim = VelocityLimits(a_lat_max=tires.a_lat_max if tires is not None else DEFAULT_A_LAT, margin=planning_margin)
    if raceline is None:
        try:
            rl = generate_raceline(track.table, lim, margin=raceline_margin)
        except ValueError as e:
            raise TrackFileError(f"{source}: {e}") from None
    else:
        rl = read_raceline(raceline)
        _check_inside(track, rl, raceline)
        if raceline_speeds == "replan" and not planned_for_tires:
            rl = _replanned(rl, lim, raceline, tires)
    track.set_raceline(rl)
    return track


def _preset_grip(tires) -> bool:
    """Whether ``tires`` (None: the default preset) grip like the preset of their name (shipped racelines are planned for it)."""
    from envs.sim.vehicle import load_tires  # envs.sim imports this module

    return tires is None or load_tires(tires.name).a_lat_max == tires.a_lat_max


def _replanned(rl: RacelineData, lim: VelocityLimits, path: str | Path, tires) -> RacelineData:
    """The file's path with the speed profile of ``lim``; warns where the file's speeds exceeded it."""
    plan = replan_speeds(rl, lim)
    line = ClosedCurve(plan.xy, spacing=GRID)
    s_file = np.array([line.project(x, y)[0] for x, y in rl.xy])
    v_plan = np.interp(s_file, plan.s, plan.vx, period=line.length)
    excess = rl.vx - v_plan
    i = int(np.argmax(excess / v_plan))
    if excess[i] > SPEED_TOLERANCE * v_plan[i]:
        grip = f"the {tires.name} tires" if tires is not None else f"a {DEFAULT_A_LAT} m/s^2 grip limit"
        warnings.warn(f"{path}: the file's speeds exceed the grip limit of {grip} (planned at {lim.margin:.0%} of it) by up to "
                      f"{excess[i]:.2f} m/s ({100 * excess[i] / v_plan[i]:.0f} %) at s={rl.s[i]:.1f} m, x={rl.x[i]:.2f}, "
                      f"y={rl.y[i]:.2f}; its speed profile is re-planned for these tires along its path "
                      "(track.raceline_speeds=file keeps the file's speeds)", TrackWarning, stacklevel=3)
    return plan


def _check_inside(track: Track, rl: RacelineData, path: str | Path) -> None:
    """A raceline file's points must lie on the track (a raceline of another track, or shifted, would
    start every lap with a boundary violation)."""
    outside = [i for i, (x, y) in enumerate(rl.xy) if not track.contains(x, y)]
    if outside:
        i = outside[0]
        raise TrackFileError(f"{path}: {len(outside)} of {len(rl.x)} raceline points lie outside the track of "
                             f"{track.source} (first: point {i} at x={rl.x[i]:.2f}, y={rl.y[i]:.2f}); "
                             "is it the raceline of this track?")
