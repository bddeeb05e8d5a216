"""MAP: the steering look-up table (controllers/map_lut.py) and the controller (controllers/map.py)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from controllers.map import MAPController, build_map
from controllers.map_lut import LUTS_DIR, LutFileError, SteeringLUT, generate_lut, main, read_lut, speed_axis, write_lut
from envs.sim import SimCar, VehicleParams, load_tires
from envs.sim import dynamics as dyn
from envs.sim.vehicle import param_vector
from pipeline.runs.protocol import drive

VEH = VehicleParams()
CONF = Path(__file__).resolve().parents[1] / "conf" / "controller"


@pytest.fixture(scope="module", params=["turbo", "tpu"])
def shipped(request) -> tuple[SteeringLUT, object]:
    return read_lut(LUTS_DIR / f"{request.param}.csv"), load_tires(request.param)


def pinned_a_lat(tires, v: float, steer: float, seconds: float = 6.0, dt: float = 0.005) -> float:
    """Independent steady state: v_x reset to v after every step (instead of the generator's speed loop)."""
    p = param_vector(VEH, tires)
    x = dyn.new_state(vx=v)
    x[dyn.DELTA] = steer
    for _ in range(int(seconds / dt)):
        dyn.integrate(x, steer, v, p, dt, 1)
        x[dyn.VX] = v
    return float(x[dyn.R] * v)


def test_shipped_tables_are_current(shipped):
    """The shipped CSVs equal a fresh generation from the nominal vehicle (regenerate if the model changed)."""
    lut, tires = shipped
    fresh = generate_lut(VEH, tires)
    assert np.array_equal(np.isnan(fresh.a_lat), np.isnan(lut.a_lat)), \
        f"{lut.source} is stale: python -m controllers.map_lut --tires {tires.name}"
    np.testing.assert_allclose(fresh.a_lat, lut.a_lat, atol=2e-6, equal_nan=True)


def test_axes(shipped):
    lut, _ = shipped
    np.testing.assert_allclose(lut.speeds, np.arange(5, 101) / 10)
    fine, coarse = lut.steers[lut.steers <= 0.1], lut.steers[lut.steers > 0.1]
    np.testing.assert_allclose(np.diff(fine), 0.1 / 30, atol=2e-6)
    assert coarse[-1] == pytest.approx(VEH.max_steer)
    np.testing.assert_allclose(np.diff(coarse[:-1]), 0.01, atol=2e-6)


@pytest.mark.parametrize("v, frac", [(1.0, 0.5), (3.0, 0.3), (5.0, 0.6), (7.0, 0.8), (9.5, 0.4)])
def test_table_reproduces_model_steady_state(shipped, v, frac):
    lut, tires = shipped
    i = int(np.argmin(abs(lut.speeds - v)))
    j = int(frac * (lut.valid[i] - 1))
    assert lut.a_lat[i, j] == pytest.approx(pinned_a_lat(tires, v, lut.steers[j]), rel=0.01, abs=0.01)


def test_rows_rise_to_the_grip_limit_and_are_cut_after_it(shipped):
    lut, tires = shipped
    for v, row, n in zip(lut.speeds, lut.a_lat, lut.valid):
        assert np.all(np.diff(row[:n]) > 0) and np.all(np.isnan(row[n:]))
        if v >= 3.0:  # dynamic regime: saturates before full lock, within a 0.01 rad step of the limit
            assert n < len(lut.steers)
            assert 0.85 * tires.a_lat_max < row[n - 1] < 1.01 * tires.a_lat_max, v
    assert lut.valid[0] == len(lut.steers)  # kinematic at 0.5 m/s: no saturation


def test_inverse_round_trips_below_saturation(shipped):
    lut, _ = shipped
    for i in range(0, len(lut.speeds), 7):
        n = lut.valid[i]
        steers = np.linspace(0.0, lut.steers[n - 1], 23)
        for d in steers:
            a = float(np.interp(d, lut.steers[:n], lut.a_lat[i, :n]))
            assert lut.steer(lut.speeds[i], a) == pytest.approx(d, abs=1e-9)
            assert lut.steer(lut.speeds[i], -a) == pytest.approx(-d, abs=1e-9)
        # Above the row's maximum: the steering at the maximum.
        assert lut.steer(lut.speeds[i], 2.0 * lut.a_lat[i, n - 1]) == pytest.approx(lut.steers[n - 1])


def test_inverse_between_speed_rows_matches_the_model(shipped):
    """Off-grid speed and steering: the interpolated inverse recovers the simulated steering angle."""
    lut, tires = shipped
    for v, d in [(2.25, 0.12), (3.75, 0.05), (6.35, 0.03)]:
        assert lut.steer(v, pinned_a_lat(tires, v, d)) == pytest.approx(d, rel=0.03)


def test_write_read_round_trip(tmp_path, shipped):
    lut, _ = shipped
    write_lut(tmp_path / "lut.csv", lut, "a comment\nover two lines")
    back = read_lut(tmp_path / "lut.csv")
    np.testing.assert_array_equal(back.speeds, lut.speeds)
    np.testing.assert_allclose(back.a_lat, lut.a_lat, atol=1e-6, equal_nan=True)


GOOD_HEADER = "v_x\\steer, 0.0, 0.1, 0.2\n"


@pytest.mark.parametrize("text, problem", [
    ("", "no header row"),
    ("# only a comment\n", "no header row"),
    (GOOD_HEADER, "no data rows"),
    (GOOD_HEADER + "1.0, 0.0, 0.5, abc\n", "non-numeric"),
    (GOOD_HEADER + "1.0, 0.0, 0.5\n", "expected 4 columns"),
    (GOOD_HEADER + "1.0, 0.0, 0.5, 0.9, 1.2\n", "expected 4 columns"),
    ("v_x\\steer, 0.0, 0.2, 0.1\n1.0, 0.0, 0.5, 0.9\n", "steering axis"),
    ("v_x\\steer, 0.05, 0.1, 0.2\n1.0, 0.0, 0.5, 0.9\n", "steering axis"),
    (GOOD_HEADER + "2.0, 0.0, 0.5, 0.9\n1.0, 0.0, 0.5, 0.9\n", "speeds"),
    (GOOD_HEADER + "1.0, 0.0, , 0.9\n", "only be empty after"),
    (GOOD_HEADER + "1.0, 0.0, nan, nan\n", "at least 2 values"),
    (GOOD_HEADER + "1.0, 0.0, 0.9, 0.5\n", "increase strictly"),
])
def test_malformed_lut_files_raise_a_clear_error(tmp_path, text, problem):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(LutFileError, match=problem) as err:
        read_lut(path)
    assert isinstance(err.value, ValueError) and str(path) in str(err.value)


def test_missing_lut_file(tmp_path):
    with pytest.raises(LutFileError, match="not found"):
        read_lut(tmp_path / "nope.csv")


def test_saturated_cells_are_empty_in_the_file(tmp_path):
    write_lut(tmp_path / "lut.csv", read_lut(LUTS_DIR / "turbo.csv"))
    row_7 = next(line for line in (tmp_path / "lut.csv").read_text().splitlines() if line.startswith("7.000000,"))
    assert row_7.endswith(",,")


def test_cli_regenerates_from_a_tire_file_with_vehicle_overrides(tmp_path, capsys):
    out = tmp_path / "mine.csv"
    tire_file = Path(__file__).resolve().parents[1] / "conf" / "tires" / "tpu.yaml"
    main(["--tires", str(tire_file), "--vehicle", "m=4.2", "--v-max", "3.0", "--out", str(out)])
    lut = read_lut(out)
    np.testing.assert_allclose(lut.speeds, speed_axis(v_max=3.0))
    assert "m=4.2" in out.read_text().splitlines()[0] and "wrote" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="KEY=VALUE"):
        main(["--vehicle", "mass=4.2", "--out", str(out)])


def test_config_and_builder(c_track):
    cfg = yaml.safe_load((CONF / "map.yaml").read_text())
    pp = yaml.safe_load((CONF / "pp.yaml").read_text())
    assert cfg["name"] == "map" and cfg["lut"] is None and set(cfg) - {"lut"} == set(pp)
    ctrl = build_map(cfg, c_track, VEH, "tpu")
    assert isinstance(ctrl, MAPController) and ctrl.lut.source.endswith("tpu.csv")
    assert ctrl.p.wheelbase == VEH.wheelbase and ctrl.p.lookahead_gain == cfg["lookahead_gain"]
    assert build_map({**cfg, "lut": str(LUTS_DIR / "turbo.csv")}, c_track, VEH, "tpu").lut.source.endswith("turbo.csv")
    with pytest.raises(ValueError, match="python -m controllers.map_lut"):
        build_map(cfg, c_track, VEH, "custom")
    with pytest.raises(ValueError, match="lookahead_gian"):
        build_map({**cfg, "lookahead_gian": 0.5}, c_track, VEH, "turbo")


@pytest.mark.parametrize("track_name", ["c_track", "y_track"])
def test_map_drives_a_clean_flying_lap(request, track_name, turbo):
    track = request.getfixturevalue(track_name)
    cfg = yaml.safe_load((CONF / "map.yaml").read_text())
    trace = drive(SimCar(track, VEH, turbo), build_map(cfg, track, VEH, "turbo"), track,
                  until=lambda laps: len(laps) >= 2, max_time=60)
    assert len(trace.laps) == 2
    flying = trace.laps[1]
    assert flying.clean, f"{track_name}: {flying.violations} boundary violation(s) in the flying lap"
