"""Generated race circuits (envs/tracks/generate.py): closed, simple, drivable, seeded, from 30 m to 450 m."""
from __future__ import annotations

import subprocess
import sys
from functools import lru_cache

import numpy as np
import pytest

from envs.geometry import first_crossing
from envs.tracks.curve import ClosedCurve
from envs.tracks.generate import generate_centerline
from envs.tracks.io import read_centerline
from envs.tracks.raceline import VelocityLimits, generate_raceline
from envs.tracks.track import Track

LENGTHS = (30.0, 60.0, 150.0, 250.0, 450.0)


@lru_cache(maxsize=None)
def circuit(seed: int, length: float) -> np.ndarray:
    return generate_centerline(seed, length)


def boundaries(table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xy = table[:, :2]
    t = np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)
    nrm = np.stack([-t[:, 1], t[:, 0]], 1) / np.hypot(*t.T)[:, None]
    return xy + table[:, 3:4] * nrm, xy - table[:, 2:3] * nrm


@pytest.mark.parametrize("length", LENGTHS)
@pytest.mark.parametrize("seed", range(6))
def test_circuit_is_closed_simple_and_drivable(seed, length):
    table = circuit(seed, length)
    xy = table[:, :2]
    steps = np.hypot(*np.diff(np.vstack([xy, xy[:1]]), axis=0).T)
    assert steps.min() >= 0.1 and steps.max() <= 0.5  # closed: the seam is an ordinary step, last point not repeated
    assert steps.sum() == pytest.approx(length, rel=0.05)
    width = table[:, 2] + table[:, 3]
    assert width.min() >= 1.8 - 1e-9 and width.max() <= 3.0 + 1e-9 and table[:, 2:].min() > 0
    left, right = boundaries(table)
    assert first_crossing(left, left, True)[0] < 0 and first_crossing(right, right, True)[0] < 0
    assert first_crossing(left, right, False)[0] < 0
    curve = ClosedCurve(xy, spacing=0.1)
    radius = 1.0 / np.abs(curve.curvature(curve.s_knots[:-1]))
    assert radius.min() >= np.maximum(table[:, 2], table[:, 3]).max() + 0.5  # the boundary offsets never fold
    assert radius.min() < 5.0  # a hairpin
    # a straight: some stretch of 10 % of the lap whose chord is its length (to 0.5 %)
    m = int(round(0.1 * len(xy)))
    chord = np.hypot(*(np.roll(xy, -m, axis=0) - xy).T)
    arc = np.cumsum(np.concatenate([[0.0], steps, steps]))
    assert np.max(chord / (arc[m:m + len(xy)] - arc[:len(xy)])) > 0.995
    near = np.roll(xy, 10, axis=0)[:21]  # the start is on a straight: 2 m either side of it
    assert np.hypot(*(near[-1] - near[0])) > 0.998 * np.hypot(*np.diff(near, axis=0).T).sum()


@pytest.mark.parametrize("seed, length", [(0, 30.0), (2, 60.0), (3, 150.0)])
def test_width_scale_narrows_the_same_circuit_and_stays_drivable(seed, length):
    """track.width_scale=0.7: the widths of a narrow lab track (1.26-2.1 m); scale 1 is the default circuit."""
    assert np.array_equal(generate_centerline(seed, length, width_scale=1.0), circuit(seed, length))
    table = generate_centerline(seed, length, width_scale=0.7)
    width = table[:, 2] + table[:, 3]
    assert width.min() >= 0.7 * 1.8 - 1e-9 and width.max() <= 0.7 * 3.0 + 1e-9
    assert width.mean() < 0.8 * (circuit(seed, length)[:, 2:].sum(1)).mean()
    xy = table[:, :2]
    curve = ClosedCurve(xy, spacing=0.1)
    assert (1.0 / np.abs(curve.curvature(curve.s_knots[:-1]))).min() >= np.maximum(table[:, 2], table[:, 3]).max() + 0.5
    left, right = boundaries(table)
    assert first_crossing(left, right, False)[0] < 0


@pytest.mark.parametrize("length", [30.0, 45.0, 80.0, 250.0])
def test_tight_corners_turn_like_a_lab_track_and_stay_drivable(length):
    """corners=tight: hairpins and S-bends near a lab track's (the C-track: 1.14 m of centreline radius at 0.75 m
    of half-width), every point still turning outside its own inner boundary; the standard rule is untouched."""
    tight = [generate_centerline(seed, length, width_scale=0.8, corners="tight") for seed in range(4)]
    standard = [generate_centerline(seed, length, width_scale=0.8) for seed in range(4)]
    for table in tight:
        xy = table[:, :2]
        steps = np.hypot(*np.diff(np.vstack([xy, xy[:1]]), axis=0).T)
        assert steps.sum() == pytest.approx(length, rel=0.05)
        curve = ClosedCurve(xy, spacing=0.1)
        radius = 1.0 / np.abs(curve.curvature(curve.s_knots[:-1]))
        half = np.interp(curve.s_knots[:-1], np.concatenate([[0.0], np.cumsum(steps)[:-1]]),
                         np.maximum(table[:, 2], table[:, 3]))
        assert np.all(radius >= half + 0.15)  # the rule's 0.2 m at the table's points; the spline between them
        left, right = boundaries(table)
        assert first_crossing(left, left, True)[0] < 0 and first_crossing(right, right, True)[0] < 0
        assert first_crossing(left, right, False)[0] < 0

    def tightest(table):
        curve = ClosedCurve(table[:, :2], spacing=0.1)
        return 1.0 / np.abs(curve.curvature(curve.s_knots[:-1])).max()
    assert np.median([tightest(t) for t in tight]) < 0.85 * np.median([tightest(t) for t in standard])
    assert np.array_equal(generate_centerline(0, length, corners="standard"), circuit(0, length))


def test_width_scale_out_of_range_is_one_clear_error():
    with pytest.raises(ValueError, match="width_scale must be a factor between 0.5 and 1.5, got 0.2"):
        generate_centerline(0, 60.0, width_scale=0.2)
    with pytest.raises(ValueError, match="give it with width null"):
        generate_centerline(0, 60.0, width=2.0, width_scale=0.8)
    with pytest.raises(ValueError, match="corners must be one of standard, tight, got 'sharp'"):
        generate_centerline(0, 60.0, corners="sharp")


@pytest.mark.parametrize("seed, length", [(0, 30.0), (1, 60.0), (1, 250.0), (5, 450.0)])
def test_circuit_loads_as_a_track_with_a_raceline(seed, length):
    """Circuits whose raceline solves quickly: on some others (e.g. seed 1 at 450 m) the solver takes 5-40 s."""
    table = np.array(circuit(seed, length))
    track = Track("gen", table, generate_raceline(table, VelocityLimits(a_lat_max=6.0)))
    assert track.contains(*track.start_pose[:2])
    assert track.raceline.vx.max() > (6.0 if length < 100 else 8.0)


def test_same_seed_same_circuit_other_seed_other_circuit():
    a, b = generate_centerline(7, 120.0), generate_centerline(7, 120.0)
    assert np.array_equal(a, b)
    c = generate_centerline(8, 120.0)
    assert a.shape != c.shape or np.abs(a - c).max() > 1.0


def test_constant_width_and_bad_width():
    table = generate_centerline(1, 80.0, width=2.4, noise=0.0)
    assert np.allclose(table[:, 2:], 1.2)
    for bad in (0.5, 7.0):
        with pytest.raises(ValueError, match="width must be .* between 1.0 and 6.0 m"):
            generate_centerline(1, 80.0, width=bad)


def test_cli_writes_centerline_and_preview(tmp_path):
    cmd = [sys.executable, "-m", "envs.tracks.generate", "--seed", "4", "--length", "60", "--out", str(tmp_path / "t")]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "min radius" in out.stdout and len(out.stdout.strip().splitlines()) == 1
    assert np.allclose(read_centerline(tmp_path / "t" / "centerline.csv"), generate_centerline(4, 60.0), atol=1e-4)
    assert (tmp_path / "t" / "preview.png").stat().st_size > 1000
    bad = subprocess.run(cmd[:-2] + ["--width", "9", "--out", str(tmp_path / "u")], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "error: width must be a total track width between 1.0 and 6.0 m, got 9" in bad.stderr
    assert not (tmp_path / "u").exists()


def test_track_generated_is_one_override():
    """``track=generated track.seed=N track.length=L``: the circuit of that seed and length, named after both."""
    from envs.sim import load_tires
    from envs.world import make_track
    from rl_env.factory import default_config, generated_track

    cfg = default_config(["track=generated", "track.seed=1", "track.length=60"])
    assert generated_track("1:60") == cfg["track"]  # what pipeline.tune/baselines/headroom --generated 1:60 build
    track = make_track(cfg["track"], load_tires("turbo"))
    assert track.name == "gen_s1_60m"
    assert track.center.length == pytest.approx(60.0, rel=0.05)
    np.testing.assert_allclose(track.centerline, generate_centerline(1, 60.0))
