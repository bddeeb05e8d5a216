"""Reading and writing the field's track files.

Centreline: TUM racetrack-database / f1tenth_racetracks CSV, ``# x_m, y_m, w_tr_right_m, w_tr_left_m``,
comma separated, ``#`` comment lines, a closed loop (the first point may be repeated at the end).
Raceline: f1tenth_racetracks CSV, ``# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2``,
semicolon separated, a closed loop too.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


class TrackFileError(ValueError):
    """A track or raceline file is missing or malformed; the message names the file and the problem."""


class TrackWarning(UserWarning):
    """A track or raceline file was loaded with a change (smoothed centreline, clipped widths, re-planned
    speeds); the message names the file, what changed, where and by how much."""


CENTERLINE_COLUMNS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
RACELINE_COLUMNS = ("s_m", "x_m", "y_m", "psi_rad", "kappa_radpm", "vx_mps", "ax_mps2")


def _read_table(path: Path, sep: str, columns: tuple[str, ...], what: str) -> tuple[np.ndarray, list[int]]:
    """The numeric rows of a track file and their line numbers; every problem is one line naming the file."""
    path = Path(path)
    if path.is_dir():
        raise TrackFileError(f"{what} file not found: {path} is a directory")
    if not path.is_file():
        raise TrackFileError(f"{what} file not found: {path}")
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise TrackFileError(f"{path}: not a text file ({what} files are CSV)") from None
    except OSError as e:
        raise TrackFileError(f"{path}: cannot read the {what} file ({e.strerror})") from None
    rows, lines = [], []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f for f in line.split(sep)]
        if len(fields) != len(columns):
            raise TrackFileError(
                f"{path}:{lineno}: expected {len(columns)} '{sep}'-separated columns "
                f"({', '.join(columns)}), got {len(fields)}: {raw!r}"
            )
        try:
            values = [float(f) for f in fields]
        except ValueError:
            hint = " (a header line must start with '#')" if not rows else ""
            raise TrackFileError(f"{path}:{lineno}: non-numeric value in {raw!r}{hint}") from None
        if not np.all(np.isfinite(values)):
            raise TrackFileError(f"{path}:{lineno}: non-finite value in {raw!r}")
        rows.append(values)
        lines.append(lineno)
    if not rows:
        raise TrackFileError(f"{path}: no {what} points (the file is empty or has only '#' comment lines; "
                             f"expected rows {', '.join(columns)})")
    if len(rows) < 4:
        raise TrackFileError(f"{path}: {what} needs at least 4 points, found {len(rows)}")
    return np.asarray(rows, dtype=float), lines


def _check_points(path: Path, xy: np.ndarray, lines: list[int], what: str) -> None:
    """Consecutive points must differ (a spline through them needs a direction)."""
    steps = np.hypot(*np.diff(xy, axis=0).T)
    if np.all(steps < 1e-9):
        raise TrackFileError(f"{path}: all {len(xy)} {what} points are the same point ({xy[0, 0]:g}, {xy[0, 1]:g})")
    rep = np.nonzero(steps < 1e-9)[0]
    if len(rep):
        i = int(rep[0]) + 1
        raise TrackFileError(f"{path}:{lines[i]}: {what} point ({xy[i, 0]:g}, {xy[i, 1]:g}) repeats the one before it "
                             "(consecutive points must differ)")


def repeats_first(xy: np.ndarray) -> bool:
    """Whether the last point closes the loop by repeating the first (closer to it than a quarter of the
    median point spacing: files round their coordinates, and a near-zero last segment would kink the spline)."""
    steps = np.hypot(*np.diff(xy, axis=0).T)
    return bool(np.hypot(*(xy[-1] - xy[0])) < 0.25 * np.median(steps))


def read_centerline(path: str | Path) -> np.ndarray:
    """Return an (N, 4) array x, y, w_right, w_left; widths must be positive."""
    data, lines = _read_table(Path(path), ",", CENTERLINE_COLUMNS, "centreline")
    bad = np.nonzero(np.any(data[:, 2:] <= 0.0, axis=1))[0]
    if len(bad):
        raise TrackFileError(f"{path}:{lines[bad[0]]}: track widths must be > 0 (first bad point: row {bad[0]} = "
                             f"{data[bad[0]].tolist()})")
    _check_points(Path(path), data[:, :2], lines, "centreline")
    return data


@dataclass
class RacelineData:
    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    kappa: np.ndarray
    vx: np.ndarray
    ax: np.ndarray

    @property
    def xy(self) -> np.ndarray:
        return np.stack([self.x, self.y], axis=1)


def read_raceline(path: str | Path) -> RacelineData:
    """The raceline's points (a closed loop like the centreline; a repeated first point at the end is dropped)."""
    data, lines = _read_table(Path(path), ";", RACELINE_COLUMNS, "raceline")
    back = np.nonzero(np.diff(data[:, 0]) <= 0)[0]
    if len(back):
        raise TrackFileError(f"{path}:{lines[back[0] + 1]}: s_m must increase strictly along the raceline")
    if np.any(data[:, 5] < 0):
        raise TrackFileError(f"{path}:{lines[int(np.argmax(data[:, 5] < 0))]}: vx_mps must be >= 0")
    xy = data[:, 1:3]
    _check_points(Path(path), xy, lines, "raceline")
    steps = np.hypot(*np.diff(xy, axis=0).T)
    gap = float(np.hypot(*(xy[-1] - xy[0])))
    if gap > 5.0 * float(np.median(steps)):
        raise TrackFileError(f"{path}: the raceline does not close: last point is {gap:.2f} m from the first "
                             f"(median point spacing {np.median(steps):.2f} m); it must be a closed loop around the track")
    if repeats_first(xy):
        data = data[:-1]
    return RacelineData(*data.T.copy())


def write_centerline(path: str | Path, data: np.ndarray) -> None:
    np.savetxt(path, data, fmt="%.4f", delimiter=",", header=", ".join(CENTERLINE_COLUMNS), comments="# ")


def write_raceline(path: str | Path, rl: RacelineData, comment: str = "") -> None:
    table = np.stack([rl.s, rl.x, rl.y, rl.psi, rl.kappa, rl.vx, rl.ax], axis=1)
    header = f"{comment}\n\n" + "; ".join(RACELINE_COLUMNS)
    np.savetxt(path, table, fmt="%.5f", delimiter="; ", header=header, comments="# ")
