"""Reading and writing the field's track files.

Centreline: TUM racetrack-database / f1tenth_racetracks CSV, ``# x_m, y_m, w_tr_right_m, w_tr_left_m``,
comma separated, ``#`` comment lines, the last point not repeated.
Raceline: f1tenth_racetracks CSV, ``# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2``,
semicolon separated.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


class TrackFileError(ValueError):
    """A track or raceline file is missing or malformed; the message names the file and the problem."""


CENTERLINE_COLUMNS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
RACELINE_COLUMNS = ("s_m", "x_m", "y_m", "psi_rad", "kappa_radpm", "vx_mps", "ax_mps2")


def _read_table(path: Path, sep: str, columns: tuple[str, ...], what: str) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise TrackFileError(f"{what} file not found: {path}")
    rows = []
    for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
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
            raise TrackFileError(f"{path}:{lineno}: non-numeric value in {raw!r}") from None
        if not np.all(np.isfinite(values)):
            raise TrackFileError(f"{path}:{lineno}: non-finite value in {raw!r}")
        rows.append(values)
    if len(rows) < 4:
        raise TrackFileError(f"{path}: {what} needs at least 4 points, found {len(rows)}")
    return np.asarray(rows, dtype=float)


def read_centerline(path: str | Path) -> np.ndarray:
    """Return an (N, 4) array x, y, w_right, w_left; widths must be positive."""
    data = _read_table(Path(path), ",", CENTERLINE_COLUMNS, "centreline")
    bad = np.nonzero(np.any(data[:, 2:] <= 0.0, axis=1))[0]
    if len(bad):
        raise TrackFileError(f"{path}: track widths must be > 0 (first bad point: row {bad[0]} = {data[bad[0]].tolist()})")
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
    data = _read_table(Path(path), ";", RACELINE_COLUMNS, "raceline")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise TrackFileError(f"{path}: s_m must increase strictly along the raceline")
    if np.any(data[:, 5] < 0):
        raise TrackFileError(f"{path}: vx_mps must be >= 0")
    return RacelineData(*data.T.copy())


def write_centerline(path: str | Path, data: np.ndarray) -> None:
    np.savetxt(path, data, fmt="%.4f", delimiter=",", header=", ".join(CENTERLINE_COLUMNS), comments="# ")


def write_raceline(path: str | Path, rl: RacelineData, comment: str = "") -> None:
    table = np.stack([rl.s, rl.x, rl.y, rl.psi, rl.kappa, rl.vx, rl.ax], axis=1)
    header = f"{comment}\n\n" + "; ".join(RACELINE_COLUMNS)
    np.savetxt(path, table, fmt="%.5f", delimiter="; ", header=header, comments="# ")
