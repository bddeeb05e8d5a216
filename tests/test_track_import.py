"""Importing real tracks (envs/tracks): centrelines from maps and scaled F1 circuits, racelines from other planners.

Synthetic centrelines stand in for them: ellipses whose tips are hairpins with a radius 7 % under the
2.2 m track's half-width (as in a scaled F1 circuit), clockwise, noisy, unevenly spaced, closed with a
repeated point, with varying widths; and racelines planned for another car's grip.
"""
from __future__ import annotations

import dataclasses
import re
import warnings

import numpy as np
import pytest

from envs.tracks import Track, TrackFileError, TrackWarning, load_track, read_raceline
from envs.tracks.curve import ClosedCurve
from envs.tracks.io import RacelineData, write_centerline, write_raceline
from envs.tracks.raceline import VelocityLimits, replan_speeds
from envs.tracks.track import CLIP_RATIO, DATA_DIR
from envs.world import ConfigError, make_track

HALF = 1.1  # m, half-width of the F1TENTH circuits (2.2 m wide)


def ellipse(a: float, r_tip: float, spacing: float = 0.2, steps: np.ndarray | None = None) -> np.ndarray:
    """Counter-clockwise ellipse with semi-axis ``a`` and radius ``r_tip`` at its tips (x = +-a), sampled every
    ``spacing`` metres of arc length, or at the arc-length ``steps`` given."""
    t = np.linspace(0.0, 2.0 * np.pi, 20000, endpoint=False)
    curve = ClosedCurve(np.column_stack([a * np.cos(t), np.sqrt(a * r_tip) * np.sin(t)]), spacing=0.01)
    s = np.arange(0.0, curve.length - spacing / 2, spacing) if steps is None else np.cumsum(np.concatenate([[0.0], steps]))
    return curve.position(s[s < curve.length - 0.05])


def table(xy: np.ndarray, w_right: float | np.ndarray = HALF, w_left: float | np.ndarray = HALF) -> np.ndarray:
    return np.column_stack([xy, np.broadcast_to(w_right, len(xy)), np.broadcast_to(w_left, len(xy))])


def recorded(load, *args, **kwargs):
    """``load(*args, **kwargs)`` and the messages of the TrackWarnings it gave."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = load(*args, **kwargs)
    return out, [str(w.message) for w in caught if issubclass(w.category, TrackWarning)]


def load_file(tmp_path, tab: np.ndarray, tires, **kwargs):
    path = tmp_path / "centerline.csv"
    write_centerline(path, tab)
    return recorded(load_track, "custom", centerline=path, tires=tires, **kwargs)


def clipped_m(w: np.ndarray) -> float:
    return 0.1 * float(np.sum(w < HALF - 1e-9))


def raceline_on_track(track: Track) -> bool:
    return all(track.contains(x, y) for x, y in track.raceline.curve.points[::4])


@pytest.mark.parametrize("direction", ["counter-clockwise", "clockwise"])
def test_hairpin_a_little_under_the_half_width_is_clipped_with_one_warning(tmp_path, turbo, direction):
    xy = ellipse(20.0, 1.02)
    inner = "left" if direction == "counter-clockwise" else "right"
    track, notes = load_file(tmp_path, table(xy if inner == "left" else xy[::-1]), turbo)
    w_in, w_out = (track.w_left, track.w_right) if inner == "left" else (track.w_right, track.w_left)
    assert len(notes) == 1 and notes[0].startswith(f"{tmp_path / 'centerline.csv'}: {inner} half-width clipped"), notes
    assert "\n" not in notes[0] and "on the inside of 2 turns" in notes[0] and "would fold over itself" in notes[0]
    cut, x, y, metres = map(float, re.search(r"by up to ([\d.]+) cm near x=(\S+), y=(\S+), over ([\d.]+) m", notes[0]).groups())
    assert abs(abs(x) - 20.0) < 0.5 and abs(y) < 0.5  # at a tip
    assert cut == pytest.approx(100 * (HALF - w_in.min()), abs=0.05) and 5.0 < cut < 25.0
    assert metres == pytest.approx(clipped_m(w_in), abs=0.05) and metres < 10.0
    assert np.all(w_out == HALF)
    kappa = np.abs(track.center.curvature(np.arange(0.0, track.center.length, 0.1)))
    assert np.max(w_in * kappa) <= CLIP_RATIO + 1e-6
    assert raceline_on_track(track)  # generated inside the clipped boundaries


@pytest.mark.parametrize("variant", ["repeated closing point", "uneven spacing", "varying widths"])
def test_real_map_centrelines_load_and_get_a_raceline(tmp_path, turbo, variant):
    rng = np.random.default_rng(3)
    xy = ellipse(20.0, 2.0)
    tab = {"repeated closing point": lambda: table(np.vstack([xy, xy[:1]])),
           "uneven spacing": lambda: table(ellipse(20.0, 2.0, steps=rng.choice([0.05, 0.1, 0.3, 0.6, 1.0], 1000))),
           "varying widths": lambda: table(xy, 0.9 + 0.3 * np.sin(np.linspace(0, 6 * np.pi, len(xy))), 1.2 - 0.2 * rng.random(len(xy))),
           }[variant]()
    track, notes = load_file(tmp_path, tab, turbo)
    assert notes == []
    assert track.center.length == pytest.approx(ClosedCurve(xy, spacing=0.1).length, rel=2e-3)
    assert raceline_on_track(track) and track.contains(*track.start_pose[:2])
    if variant == "varying widths":
        assert track.w_right.min() == pytest.approx(0.6, abs=0.01) and track.w_left.max() <= 1.2


@pytest.mark.parametrize("noise", [0.02, 0.05])
def test_noisy_map_centreline_is_smoothed_and_clipped_little(turbo, noise):
    """A 250 m circuit from a map: 0.2 m points scattered by a few cm; the raw spline's curvature would
    clip the walls almost everywhere, the smoothed one only in the two hairpins."""
    xy = ellipse(60.0, 1.02)
    clean, _ = recorded(Track, "clean", table(xy))
    noisy = xy + np.random.default_rng(0).normal(0.0, noise, xy.shape)
    track, notes = recorded(Track, "noisy", table(noisy), source="map.csv")
    assert 240.0 < track.center.length < 250.0
    assert len(notes) == 2 and notes[0].startswith("map.csv: the centreline is noisy") and "smoothed over ~1 m" in notes[0]
    assert notes[1].startswith("map.csv: left half-width clipped")
    assert clipped_m(track.w_left) < clipped_m(clean.w_left) + 2.0 and clipped_m(track.w_right) == 0.0
    assert np.max(np.abs(track.center.position(track.center.s_knots[::50]) - clean.center.position(clean.center.s_knots[::50]))) < 0.3


def test_boundaries_that_really_cross_are_refused_naming_where():
    """A peanut whose waist brings the two legs 1.5 m apart: 1.1 m half-widths overlap between them."""
    ctrl = np.array([(10, 0), (7, 4), (3, 3), (0, 0.75), (-3, 3), (-7, 4), (-10, 0), (-7, -4), (-3, -3), (0, -0.75),
                     (3, -3), (7, -4)], float)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(TrackFileError) as e:
            Track("peanut", table(ClosedCurve(ctrl, spacing=0.2).points), source="peanut.csv")
    x, y = map(float, re.search(r"^peanut\.csv: the left boundary intersects itself near x=(\S+), y=(\S+) ", str(e.value)).groups())
    assert abs(x) < 3.0 and abs(y) < 0.75 and "\n" not in str(e.value)  # at the waist
    assert not caught  # no clip warning for a refused track


def test_too_wide_or_too_narrow_after_the_clip_is_refused():
    a = np.linspace(0.0, 2.0 * np.pi, 60, endpoint=False)
    circle = np.column_stack([3.0 * np.cos(a), 3.0 * np.sin(a)])
    with pytest.raises(TrackFileError, match=r"wide\.csv: the left boundary folds over itself near .* half-width 4\.00 m is 1\.3\d x "
                                             r"the turn radius .* too wide for its curvature there"):
        Track("wide", table(circle, 4.0, 4.0), source="wide.csv")
    # a 0.3 m hairpin on a 0.55 m wide track: clipping the inside leaves 0.47 m
    with pytest.raises(TrackFileError, match=r"narrow\.csv: clipping .* leaves the track 0\.4\d m wide near x=10\.00, y=0\.00, "
                                             r"under the 0\.5 m a car needs"):
        Track("narrow", table(ellipse(10.0, 0.3, spacing=0.05), 0.2, 0.35), source="narrow.csv")


@pytest.fixture(scope="module")
def foreign(tmp_path_factory):
    """A circuit with hairpins and its raceline from another planner: 0.3 m outside the centreline, speeds
    planned for 9 m/s^2 of grip at full use, 0.25 m points, closed with its first point repeated."""
    folder = tmp_path_factory.mktemp("foreign")
    write_centerline(folder / "centerline.csv", table(ellipse(20.0, 1.02)))
    x, y = ellipse(20.3, (np.sqrt(20.0 * 1.02) + 0.3) ** 2 / 20.3, spacing=0.05).T
    zero = np.zeros_like(x)
    rl = replan_speeds(RacelineData(zero, x, y, zero, zero, zero, zero), VelocityLimits(a_lat_max=9.0, margin=1.0), spacing=0.25)
    length = ClosedCurve(rl.xy, spacing=0.1).length
    closed = RacelineData(*(np.append(v, v[0]) for v in (rl.s, rl.x, rl.y, rl.psi, rl.kappa, rl.vx, rl.ax)))
    closed.s[-1] = length
    write_raceline(folder / "raceline.csv", closed)
    return folder


def test_foreign_raceline_speeds_are_replanned_for_the_tires(foreign, turbo):
    track, notes = recorded(load_track, "custom", centerline=foreign / "centerline.csv", raceline=foreign / "raceline.csv",
                            tires=turbo)
    speed = [n for n in notes if "raceline.csv:" in n]
    assert len(speed) == 1 and "\n" not in speed[0], notes
    m = re.search(r"raceline\.csv: the file's speeds exceed the grip limit of the turbo tires \(planned at 85% of it\) by up to "
                  r"([\d.]+) m/s \((\d+) %\) at s=[\d.]+ m, x=\S+, y=\S+; its speed profile is re-planned .*"
                  r"\(track\.raceline_speeds=file keeps the file's speeds\)$", speed[0])
    assert m and float(m.group(1)) > 0.5 and int(m.group(2)) == pytest.approx(100 * (np.sqrt(9.0 / (turbo.a_lat_max * 0.85)) - 1), abs=3)
    rl = track.raceline
    kappa = np.abs(rl.curve.curvature(rl.s))
    assert np.all(rl.vx <= np.sqrt(turbo.a_lat_max * 0.85 / np.maximum(kappa, 1e-9)) * 1.005)
    # the file's path, s from its first point along it
    given = read_raceline(foreign / "raceline.csv")
    assert max(abs(rl.curve.project(x, y)[1]) for x, y in given.xy) < 1e-3
    assert rl.s[0] == 0.0 and np.all(np.diff(rl.s) > 0) and rl.s[-1] < rl.length
    assert track.start_pose[:2] == pytest.approx((given.x[0], given.y[0]), abs=1e-6)


def test_raceline_speeds_file_keeps_the_files_speeds(foreign, turbo):
    track, notes = recorded(load_track, "custom", centerline=foreign / "centerline.csv", raceline=foreign / "raceline.csv",
                            tires=turbo, raceline_speeds="file")
    given = read_raceline(foreign / "raceline.csv")
    rows = [ln for ln in (foreign / "raceline.csv").read_text().splitlines() if ln and not ln.startswith("#")]
    assert len(given.vx) == len(rows) - 1  # the repeated closing point is dropped
    assert np.array_equal(track.raceline.vx, given.vx) and np.array_equal(track.raceline.s, given.s)
    assert not [n for n in notes if "raceline.csv:" in n]


def test_shipped_racelines_keep_their_speeds(turbo):
    shipped = read_raceline(DATA_DIR / "c_track" / "raceline_turbo.csv")
    track, notes = recorded(load_track, "c_track", tires=turbo)
    assert notes == [] and np.array_equal(track.raceline.vx, shipped.vx)
    # given as a file, the shipped raceline is re-planned: the same tires and margin give the same speeds
    again, notes = recorded(load_track, "c_track", raceline=DATA_DIR / "c_track" / "raceline_turbo.csv", tires=turbo)
    assert notes == []
    assert np.max(np.abs([again.raceline.speed(s) for s in shipped.s] / shipped.vx - 1.0)) < 0.01
    # tires of the preset's name with less grip: the shipped path, its speeds re-planned
    slippery = dataclasses.replace(turbo, mu=0.8)
    worn, notes = recorded(load_track, "c_track", tires=slippery)
    assert len(notes) == 1 and "raceline_turbo.csv: the file's speeds exceed the grip limit of the turbo tires" in notes[0]
    assert np.max(worn.raceline.vx) < np.max(shipped.vx)


def test_raceline_speeds_must_be_replan_or_file(turbo):
    with pytest.raises(ConfigError, match=r"^track\.raceline_speeds=fast: must be one of replan, file \(") as e:
        make_track({"name": "c_track", "raceline_speeds": "fast"}, turbo)
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match=r"raceline_speeds='fast': must be one of replan, file"):
        load_track("c_track", tires=turbo, raceline_speeds="fast")
    assert np.array_equal(make_track({"name": "c_track", "raceline_speeds": "file"}, turbo).raceline.vx,
                          read_raceline(DATA_DIR / "c_track" / "raceline_turbo.csv").vx)
