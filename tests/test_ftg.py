"""Follow-the-Gap (controllers/ftg.py): clean laps on the built-in tracks and on an unseen one,
and the gap logic on hand-made scans."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from controllers.ftg import FTG, FTGParams, bubble_radius, build_ftg, safety_border
from envs.car import CarState, Scan
from envs.sim import SimCar, VehicleParams, load_tires
from envs.sim.lidar import Lidar, LidarConfig
from envs.tracks import Track, load_track
from envs.tracks.curve import ClosedCurve
from envs.tracks.raceline import VelocityLimits, generate_raceline
from pipeline.runs.protocol import drive

CONF = Path(__file__).resolve().parents[1] / "conf" / "controller" / "ftg.yaml"
LIDAR = LidarConfig(noise_std=0.0)


@pytest.fixture(scope="module")
def tires():
    return load_tires("turbo")


def state(v: float = 0.0) -> CarState:
    return CarState(0.0, 0.0, 0.0, 0.0, v, 0.0, 0.0)


def scan_of(ranges: np.ndarray) -> Scan:
    return Scan(0.0, np.asarray(ranges, dtype=float), LIDAR.angle_min, LIDAR.angle_increment)


def scan_in(walls: list[np.ndarray]) -> Scan:
    """The noiseless scan of a car at the origin facing +x among closed wall polylines."""
    return scan_of(Lidar(walls, LIDAR).scan(0.0, 0.0, 0.0))


def unseen_track() -> Track:
    """A loop FTG was not tuned on: a fast sweeper, an S, a tight U, 2 m wide everywhere."""
    ctrl = np.array([[0, 0], [4, 0], [8, 0.5], [10, 2.5], [9.5, 5], [7, 5.5], [5.5, 4], [3.5, 4.5], [2.5, 7],
                     [0, 7.5], [-2, 6], [-2.5, 3], [-1.8, 0.8]], dtype=float)
    xy = ClosedCurve(ctrl, spacing=0.2).points
    table = np.column_stack([xy, np.ones(len(xy)), np.ones(len(xy))])
    return Track("unseen", table, generate_raceline(table, VelocityLimits(a_lat_max=6.0)))


def drive_laps(track: Track, tires, laps: int, max_time: float):
    car = SimCar(track, VehicleParams(), tires)
    return drive(car, FTG(), track, until=lambda done: len(done) >= laps, max_time=max_time)


@pytest.mark.parametrize("name", ["c_track", "y_track"])
def test_clean_laps_on_builtin_tracks(name, tires):
    trace = drive_laps(load_track(name, tires=tires), tires, laps=2, max_time=80)
    assert len(trace.laps) == 2
    assert all(lap.clean for lap in trace.laps), [lap.violations for lap in trace.laps]


def test_stays_on_an_unseen_track(tires):
    trace = drive_laps(unseen_track(), tires, laps=1, max_time=40)
    assert len(trace.laps) == 1 and trace.laps[0].clean
    assert trace.arrays()["inside"].all()


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_steers_into_the_opening_of_a_corner(side):
    """A corridor with a wall 3 m ahead that opens to one side: FTG steers toward the opening."""
    corridor = np.array([[-2, -1], [3, -1], [3, 6], [1, 6], [1, 1], [-2, 1]], dtype=float) * [1.0, side]
    ftg = FTG()
    steer, speed = ftg(state(2.0), scan_in([corridor]))
    assert np.sign(steer) == side and abs(steer) > 0.1
    assert 0.0 < speed < ftg.p.v_max  # turning: not the straight-line tier


def test_straight_corridor_goes_straight_at_full_speed():
    corridor = np.array([[-2, -1], [30, -1], [30, 1], [-2, 1]], dtype=float)
    ftg = FTG()
    steer, speed = ftg(state(3.0), scan_in([corridor]))
    assert abs(steer) < np.radians(3.0)
    assert speed == pytest.approx(ftg.p.v_max)


def test_closest_obstacle_gets_a_bubble():
    """A post 1.5 m ahead-left in open space: its beams are zeroed over atan(radius / distance)
    and the car steers away from it, into the larger free side."""
    ranges = np.full(LIDAR.n_beams, 9.5)
    angles = LIDAR.angle_min + LIDAR.angle_increment * np.arange(LIDAR.n_beams)
    post = np.abs(angles - np.radians(10.0)) < np.radians(0.5)
    ranges[post] = 1.5
    ftg = FTG()
    g = ftg.gap(state(0.0), scan_of(ranges))
    radius = bubble_radius(0.0, ftg.p)
    assert radius == pytest.approx(0.5 * ftg.p.track_width)
    half = np.arctan2(radius, 1.5)
    lo, hi = np.degrees(g.angles[g.bubble.start]), np.degrees(g.angles[g.bubble.stop - 1])
    assert lo == pytest.approx(10.0 - np.degrees(half), abs=1.0)
    assert hi == pytest.approx(10.0 + np.degrees(half), abs=1.0)
    assert np.all(g.ranges[g.bubble] == 0.0)
    assert not (g.start <= int(np.argmin(np.abs(g.angles - np.radians(10.0)))) < g.stop)  # the post is not in the gap
    steer, _ = ftg(state(0.0), scan_of(ranges))
    assert steer < 0.0


def test_bubble_grows_with_speed_up_to_its_cap():
    p = FTGParams()
    assert bubble_radius(p.v_max, p) == pytest.approx(0.5 * p.track_width + p.bubble_speed_gain)
    assert bubble_radius(100.0, FTGParams(bubble_radius_max=2.0)) == 2.0


def test_safety_border_extends_the_nearer_side_of_a_disparity():
    r = np.array([1.0, 1.0, 1.0, 5.0, 5.0, 5.0, 5.0, 5.0])
    np.testing.assert_array_equal(safety_border(r, 0.5, 2), [1, 1, 1, 1, 1, 5, 5, 5])
    np.testing.assert_array_equal(safety_border(r[::-1], 0.5, 2), [5, 5, 5, 1, 1, 1, 1, 1])
    np.testing.assert_array_equal(safety_border(r, 10.0, 2), r)  # below the threshold: untouched


@pytest.mark.parametrize("angle_deg, tier", [(40.0, 0.3), (20.0, 0.45), (5.0, 0.8), (1.0, 1.0), (-40.0, 0.3)])
def test_speed_tiers(angle_deg, tier):
    ftg = FTG()
    assert ftg.speed(np.radians(angle_deg)) == pytest.approx(tier * ftg.p.v_max)


def test_invalid_ranges_are_repaired():
    """NaN and negative beams take their neighbours' value; +inf (no return) is open space."""
    corridor = np.array([[-2, -1], [3, -1], [3, 6], [1, 6], [1, 1], [-2, 1]], dtype=float)
    clean = scan_in([corridor])
    broken = clean.ranges.copy()
    broken[500:505] = np.nan
    broken[600] = -1.0
    broken[broken >= LIDAR.max_range] = np.inf
    assert FTG()(state(2.0), scan_of(broken)) == pytest.approx(FTG()(state(2.0), clean), abs=1e-3)


def test_unusable_scans_give_clear_errors():
    ftg = FTG()
    with pytest.raises(ValueError, match="no valid LiDAR range"):
        ftg(state(), scan_of(np.full(LIDAR.n_beams, np.nan)))
    with pytest.raises(ValueError, match="too short"):
        ftg(state(), scan_of(np.ones(100)))
    with pytest.raises(ValueError, match="no scan"):
        ftg(state(), None)


def test_stops_when_boxed_in():
    _, speed = FTG()(state(1.0), scan_of(np.full(LIDAR.n_beams, 0.3)))
    assert speed == 0.0


def test_config_file_matches_the_defaults():
    cfg = yaml.safe_load(CONF.read_text())
    assert cfg["name"] == "ftg"
    ftg = build_ftg(cfg, None, VehicleParams(), "turbo")
    assert ftg.p == FTGParams() and not ftg.uses_raceline
    with pytest.raises(ValueError, match="unknown parameter"):
        build_ftg({**cfg, "lookahead_gain": 1.0}, None, VehicleParams(), "turbo")
