"""MAP's steering look-up table: steady-state lateral acceleration over (speed, steering angle).

MAP (Becker et al., "Model- and Acceleration-based Pursuit Controller for High-Performance
Autonomous Racing", ICRA 2023) turns a required lateral acceleration into a steering angle with
this table. It is generated from the simulator's own single-track Pacejka model
(``envs.sim.dynamics``): for every cell the car is held at constant v_x with a constant steering
angle until it settles, and a_lat = r * v_x is recorded. Each speed row ends at its first maximum
(tire saturation, or the first cell without a steady state because the car spins); the cells after
it are empty.

CSV format (comma separated)::

    # comment lines start with '#'
    v_x\\steer,0.000000,0.003333,...,0.418900     <- header row: steering axis [rad]
    0.500000,0.000000,0.002714,...,0.362585       <- speed v_x [m/s], then a_lat [m/s^2]
    7.000000,0.000000,0.210948,...,5.818152,,,    <- empty (or nan) after saturation

The steering axis starts at 0 and increases strictly; speeds increase strictly; every row has one
value per steering angle, the known values form a prefix of at least two cells and increase
strictly. ``read_lut`` checks all of this and raises ``LutFileError`` naming the file and line.

Regenerate for your own identified tires (or vehicle) with one command::

    python -m controllers.map_lut --tires my_tires.yaml --vehicle m=3.8 --out my_lut.csv
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, fields
from functools import cached_property
from pathlib import Path

import numba
import numpy as np

from envs.fastmath import interp
from envs.sim import dynamics as dyn
from envs.sim.vehicle import TireParams, VehicleParams, load_tires, param_vector

LUTS_DIR = Path(__file__).parent / "luts"
HEADER_LABEL = "v_x\\steer"
CHUNK_STEPS = 10  # RK4 steps between two corrections of the speed command
SPEED_GAIN = 0.5  # fraction of the speed error added to the command each chunk (an integral loop)
SETTLE_TIME = 0.5  # s: the last part of the run over which a cell must be steady
STEADY_TOL = 0.01  # m/s^2: max spread of a_lat over SETTLE_TIME for a cell to count as steady


class LutFileError(ValueError):
    """A MAP look-up table file is missing or malformed; the message names the file and the problem."""


def speed_axis(v_min: float = 0.5, v_max: float = 10.0, dv: float = 0.1) -> np.ndarray:
    """Speeds of the table rows: v_min to v_max (inclusive) in steps of dv."""
    return np.round(np.arange(v_min, v_max + 0.5 * dv, dv), 6)


def steering_axis(max_steer: float = 0.4189) -> np.ndarray:
    """Fine steps (1/300 rad) up to 0.1 rad where most of the driving happens, 0.01 rad above, up to max_steer."""
    coarse = np.arange(0.11, max_steer - 1e-9, 0.01)
    return np.round(np.concatenate([np.linspace(0.0, 0.1, 31), coarse, [max_steer]]), 6)


@dataclass(frozen=True)
class SteeringLUT:
    """a_lat[i, j] at speed ``speeds[i]`` and steering angle ``steers[j]``; NaN past saturation."""

    speeds: np.ndarray
    steers: np.ndarray
    a_lat: np.ndarray
    source: str = "<memory>"

    @cached_property
    def valid(self) -> np.ndarray:
        """Number of known cells (before saturation) per speed row."""
        return np.isfinite(self.a_lat).sum(axis=1)

    @cached_property
    def kernel_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """(speeds, steers, a_lat, valid, dv): the table as :func:`lut_steer` reads it (contiguous float arrays)."""
        dv = float((self.speeds[-1] - self.speeds[0]) / max(len(self.speeds) - 1, 1)) or 1.0
        return (np.ascontiguousarray(self.speeds, dtype=float), np.ascontiguousarray(self.steers, dtype=float),
                np.ascontiguousarray(self.a_lat, dtype=float), self.valid.astype(np.int64), dv)

    def steer(self, v: float, a_lat: float) -> float:
        """Steering angle for lateral acceleration ``a_lat`` at speed ``v`` (:func:`lut_steer`)."""
        return lut_steer(*self.kernel_args, float(v), float(a_lat))


@numba.njit(cache=True)
def lut_steer(speeds: np.ndarray, steers: np.ndarray, a_lat: np.ndarray, valid: np.ndarray, dv: float,
              v: float, a_req: float) -> float:
    """Steering angle for lateral acceleration ``a_req`` at speed ``v`` from a table (``SteeringLUT.kernel_args``).

    Linear in a_lat within a speed row (requests above the row's maximum get the steering at the maximum),
    linear between the two neighbouring speed rows (clamped to the table's speed range), sign from a_req.
    """
    n = speeds.shape[0]
    v = min(max(v, speeds[0]), speeds[n - 1])
    i = min(max(int((v - speeds[0]) / dv), 0), n - 1)
    while i + 1 < n and speeds[i + 1] <= v:  # the speed axis is near-uniform: fix up rounding
        i += 1
    while i > 0 and speeds[i] > v:
        i -= 1
    k = min(i + 1, n - 1)
    w = 0.0 if k == i else (v - speeds[i]) / (speeds[k] - speeds[i])
    a_abs = abs(a_req)
    lo = interp(a_abs, a_lat[i, :valid[i]], steers[:valid[i]])
    hi = interp(a_abs, a_lat[k, :valid[k]], steers[:valid[k]])
    return math.copysign((1.0 - w) * lo + w * hi, a_req)


def _check(speeds: np.ndarray, steers: np.ndarray, a_lat: np.ndarray, source: str, lines: list[int]) -> None:
    """Raise LutFileError unless the axes and rows have the documented shape (``lines``: row line numbers)."""
    if len(steers) < 2 or steers[0] != 0.0 or not np.all(np.diff(steers) > 0):
        raise LutFileError(f"{source}: the steering axis (header row) must start at 0 rad and increase strictly, "
                           f"got {np.array2string(steers, threshold=8)}")
    if len(speeds) == 0:
        raise LutFileError(f"{source}: no data rows")
    if not (speeds[0] > 0.0 and np.all(np.diff(speeds) > 0)):
        raise LutFileError(f"{source}: the speeds (first column) must be positive and increase strictly, "
                           f"got {np.array2string(speeds, threshold=8)}")
    for row, line in zip(a_lat, lines):
        known = np.isfinite(row)
        n = int(known.sum())
        where = f"{source}:{line}"
        if n < 2 or not known[:n].all():
            raise LutFileError(f"{where}: a row needs at least 2 values and may only be empty after its last value "
                               "(saturation)")
        if np.any(np.diff(row[:n]) <= 0):
            raise LutFileError(f"{where}: a_lat must increase strictly with the steering angle up to saturation")


def read_lut(path: str | Path) -> SteeringLUT:
    """Load and validate a table in the format of the module docstring."""
    path = Path(path)
    if not path.is_file():
        raise LutFileError(f"MAP look-up table not found: {path}")
    header: list[float] | None = None
    speeds, rows, lines = [], [], []
    for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        try:
            if header is None:
                header = [float(c) for c in cells[1:]]
                continue
            values = [float(c) if c else math.nan for c in cells]
        except ValueError:
            raise LutFileError(f"{path}:{lineno}: non-numeric value in {raw!r}") from None
        if len(values) != len(header) + 1:
            raise LutFileError(f"{path}:{lineno}: expected {len(header) + 1} columns "
                               f"(speed + {len(header)} steering angles), got {len(values)}")
        speeds.append(values[0])
        rows.append(values[1:])
        lines.append(lineno)
    if header is None:
        raise LutFileError(f"{path}: no header row with the steering axis")
    lut = SteeringLUT(np.array(speeds), np.array(header), np.array(rows).reshape(len(rows), len(header)), str(path))
    _check(lut.speeds, lut.steers, lut.a_lat, str(path), lines)
    return lut


def write_lut(path: str | Path, lut: SteeringLUT, comment: str = "") -> None:
    """Write ``lut`` in the format of the module docstring; ``comment`` lines go on top."""
    out = [f"# {c}" for c in comment.splitlines()]
    out += ["# MAP look-up table: steady-state lateral acceleration a_lat = r * v_x [m/s^2]",
            "# rows: speed v_x [m/s] (first column); columns: steering angle [rad] (header row)",
            "# empty cells: past the row's first maximum (tire saturation / no steady state)",
            ",".join([HEADER_LABEL] + [f"{d:.6f}" for d in lut.steers])]
    for v, row in zip(lut.speeds, lut.a_lat):
        out.append(",".join([f"{v:.6f}"] + [f"{a:.6f}" if np.isfinite(a) else "" for a in row]))
    Path(path).write_text("\n".join(out) + "\n")


def kinematic_state(v: float, steer: float, vehicle: VehicleParams) -> np.ndarray:
    """The no-slip cornering state at speed ``v`` with the wheels (servo) already at ``steer``."""
    x = dyn.new_state(vx=v)
    x[dyn.DELTA] = steer
    x[dyn.R] = v * math.tan(steer) / vehicle.wheelbase
    x[dyn.VY] = x[dyn.R] * vehicle.l_r
    return x


def settle(x: np.ndarray, p: np.ndarray, v: float, steer: float, duration: float = 2.0,
           dt: float = 0.005) -> tuple[float, bool]:
    """Hold the model ``p`` (state ``x``, advanced in place) at v_x = v and steering ``steer``.

    Returns (a_lat = r * v_x at the end, steady). The speed command is corrected every CHUNK_STEPS
    steps so that v_x settles on v (the P speed loop alone would leave an offset). Steady: a_lat
    varied by less than STEADY_TOL and v_x stayed within 1 % of v over the last SETTLE_TIME.
    """
    n_chunks = max(int(round(duration / (CHUNK_STEPS * dt))), 1)
    n_check = max(int(round(SETTLE_TIME / (CHUNK_STEPS * dt))), 1)
    cmd = v
    a_hist, v_hist = [], []
    for _ in range(n_chunks):
        dyn.integrate(x, steer, cmd, p, dt, CHUNK_STEPS)
        cmd += SPEED_GAIN * (v - x[dyn.VX])
        a_hist.append(x[dyn.R] * x[dyn.VX])
        v_hist.append(x[dyn.VX])
    a_tail, v_tail = np.array(a_hist[-n_check:]), np.array(v_hist[-n_check:])
    steady = bool(np.all(np.isfinite(x)) and np.ptp(a_tail) < STEADY_TOL and np.all(np.abs(v_tail - v) < 0.01 * v))
    return float(a_tail[-1]), steady


def generate_lut(vehicle: VehicleParams, tires: TireParams, speeds: np.ndarray | None = None,
                 steers: np.ndarray | None = None, duration: float = 2.0, dt: float = 0.005) -> SteeringLUT:
    """Settle every (speed, steering) cell; each row stops at its first maximum.

    Along a row each cell starts from the previous cell's steady state (a continuation in the
    steering angle), so that cells near the limit, whose yaw mode is lightly damped, settle
    within ``duration``.
    """
    speeds = speed_axis() if speeds is None else np.asarray(speeds, dtype=float)
    steers = steering_axis(vehicle.max_steer) if steers is None else np.asarray(steers, dtype=float)
    p = param_vector(vehicle, tires)
    table = np.full((len(speeds), len(steers)), np.nan)
    for i, v in enumerate(speeds):
        table[i, 0] = 0.0
        x = kinematic_state(v, steers[1], vehicle)
        for j in range(1, len(steers)):
            x[dyn.DELTA] = steers[j]
            a, steady = settle(x, p, v, steers[j], duration, dt)
            if not steady or a <= table[i, j - 1]:
                break
            table[i, j] = a
    lut = SteeringLUT(speeds, steers, table, f"generated ({tires.name} tires)")
    _check(speeds, steers, table, lut.source, [i + 1 for i in range(len(speeds))])
    return lut


def _vehicle_overrides(items: list[str]) -> dict[str, float | bool]:
    types = {f.name: f.type for f in fields(VehicleParams)}
    out: dict[str, float | bool] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in types:
            raise SystemExit(f"--vehicle expects KEY=VALUE with KEY one of: {', '.join(types)} (got {item!r})")
        out[key] = value.lower() in ("1", "true", "yes") if types[key] in (bool, "bool") else float(value)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m controllers.map_lut", description=__doc__.split("\n")[0])
    ap.add_argument("--tires", default="turbo", help="tire preset name (turbo, tpu) or a tire YAML file")
    ap.add_argument("--out", type=Path, help="output CSV (default: controllers/luts/<tires name>.csv)")
    ap.add_argument("--vehicle", action="append", default=[], metavar="KEY=VALUE",
                    help="override a VehicleParams field, e.g. --vehicle m=3.8 (repeatable)")
    ap.add_argument("--v-max", type=float, default=10.0, help="highest speed row [m/s] (0.5 to this, 0.1 steps)")
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds per cell")
    ap.add_argument("--dt", type=float, default=0.005, help="integration step [s]")
    args = ap.parse_args(argv)
    tires = load_tires(args.tires)
    overrides = _vehicle_overrides(args.vehicle)
    vehicle = VehicleParams(**overrides)
    lut = generate_lut(vehicle, tires, speed_axis(v_max=args.v_max), duration=args.duration, dt=args.dt)
    out = args.out or LUTS_DIR / f"{tires.name}.csv"
    changed = ", ".join(f"{k}={v}" for k, v in overrides.items()) or "nominal"
    write_lut(out, lut, f"generated by python -m controllers.map_lut from tires {args.tires!r} ({tires.name}), "
                        f"vehicle: {changed}, {args.duration} s per cell at dt {args.dt} s")
    print(f"wrote {out}: {len(lut.speeds)} speeds x {len(lut.steers)} steering angles, "
          f"max a_lat {np.nanmax(lut.a_lat):.2f} m/s^2")


if __name__ == "__main__":
    main()
