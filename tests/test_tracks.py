"""Track files, racelines, Frenet frame and boundary checks (envs/tracks)."""
from __future__ import annotations

import numpy as np
import pytest

from envs.sim import load_tires
from envs.tracks import Track, TrackFileError, load_track, read_raceline
from envs.tracks.curve import ClosedCurve
from envs.tracks.io import write_centerline, write_raceline
from envs.tracks.raceline import VelocityLimits, generate_raceline
from envs.tracks.track import DATA_DIR


@pytest.mark.parametrize("name, length", [("c_track", 41.0), ("y_track", 34.0)])
def test_builtin_tracks_are_lab_like(name, length, turbo):
    track = load_track(name, tires=turbo)
    assert track.center.length == pytest.approx(length, abs=0.1)
    width = track.w_left + track.w_right
    assert width.min() >= 1.5 - 1e-6 and width.max() <= 2.5 + 1e-6
    assert track.raceline.vx.max() > 6.5  # a straight long enough to pass 6.5 m/s
    assert 1.0 / np.abs(track.center.curvature(track.center.s_knots)).max() < 1.5  # tight hairpins
    # the raceline stays inside the track, and the start pose is on it
    pts = track.raceline.curve.points
    assert all(track.contains(x, y) for x, y in pts[::5])
    assert track.contains(*track.start_pose[:2])


def test_min_curvature_raceline_is_smoother_than_centerline(c_track):
    s_c = c_track.center.s_knots[:-1]
    s_r = c_track.raceline.curve.s_knots[:-1]
    k2_center = np.mean(c_track.center.curvature(s_c) ** 2) * c_track.center.length
    k2_race = np.mean(c_track.raceline.curve.curvature(s_r) ** 2) * c_track.raceline.length
    assert k2_race < 0.8 * k2_center


def test_velocity_profile_respects_gg_limits(c_track, turbo):
    rl = c_track.raceline
    kappa = rl.curve.curvature(rl.s)
    a_lat = rl.vx**2 * np.abs(kappa)
    assert a_lat.max() <= turbo.a_lat_max * 0.85 * 1.02
    assert rl.ax.max() <= 7.5 and rl.ax.min() >= -8.3
    assert rl.vx.max() <= 10.0


def test_frenet_round_trip_below_1cm(c_track):
    rng = np.random.default_rng(0)
    curve = c_track.raceline.curve
    s = np.concatenate([rng.uniform(0, curve.length, 500), [0.0, 1e-4, curve.length - 1e-4]])
    d = rng.uniform(-0.6, 0.6, len(s))
    xy = curve.to_cartesian(s, d)
    for si, di, (x, y) in zip(s, d, xy):
        s_hat, d_hat = curve.project(x, y)
        ds = (s_hat - si + curve.length / 2) % curve.length - curve.length / 2
        assert abs(ds) < 0.01 and abs(d_hat - di) < 0.01
        s_hat2, _ = curve.project(x, y, s_hint=(si + 0.2) % curve.length)
        assert abs((s_hat2 - si + curve.length / 2) % curve.length - curve.length / 2) < 0.01


def test_frenet_with_hint_stays_on_its_leg_of_a_hairpin(c_track):
    """Drive along the raceline in small steps: s must advance monotonically (seam excepted)."""
    curve = c_track.raceline.curve
    s_true = np.arange(0.0, 2 * curve.length, 0.05)
    xy = curve.to_cartesian(s_true, 0.7 * np.sin(s_true))  # weave far to both sides
    s_hint = None
    for st, (x, y) in zip(s_true, xy):
        s_hint, _ = curve.project(x, y, s_hint)
        assert abs((s_hint - st + curve.length / 2) % curve.length - curve.length / 2) < 0.05


def test_boundary_violation_is_rear_axle_outside_polygon(c_track):
    s = 5.0
    for d, inside in [(0.0, True), (c_track.w_left[50] - 0.05, True), (c_track.w_left[50] + 0.05, False),
                      (-c_track.w_right[50] - 0.05, False)]:
        x, y = c_track.center.to_cartesian(s, d)
        assert c_track.contains(x, y) == inside, d
    assert not c_track.contains(100.0, 100.0)


def test_user_track_at_f1_scale_just_works(tmp_path, turbo):
    """A 1:10 F1 circuit (~330 m, 2.2 m wide) from a centreline file, raceline generated."""
    _, ctrl = (None, np.array([[0, 0], [60, 0], [90, 20], [80, 60], [40, 70], [10, 50], [-20, 30], [-25, 5]], float))
    curve = ClosedCurve(ctrl, spacing=0.4)
    table = np.column_stack([curve.points, np.full(len(curve.points), 1.1), np.full(len(curve.points), 1.1)])
    path = tmp_path / "circuit.csv"
    write_centerline(path, table)
    track = load_track("circuit", centerline=path, tires=turbo)
    assert 250 < track.length < 400
    assert all(track.contains(x, y) for x, y in track.raceline.curve.points[::20])
    # and its raceline can be saved and read back in the f1tenth_racetracks format
    rl = read_raceline(DATA_DIR / "c_track" / "raceline_turbo.csv")
    write_raceline(tmp_path / "rl.csv", rl)
    back = read_raceline(tmp_path / "rl.csv")
    assert np.allclose(back.vx, rl.vx, atol=1e-4) and np.allclose(back.x, rl.x, atol=1e-4)
    assert np.allclose(back.s, rl.s, atol=1e-4)


def test_raceline_heading_convention_is_recomputed(c_track, tmp_path):
    """psi in files may be 0 = east or 0 = north (TUM): headings come from x/y, not from the file."""
    rl = read_raceline(DATA_DIR / "c_track" / "raceline_turbo.csv")
    rl.psi = rl.psi - np.pi / 2  # the north convention
    write_raceline(tmp_path / "north.csv", rl)
    track = load_track("c_track", raceline=tmp_path / "north.csv")
    assert track.raceline.curve.heading(0.0) == pytest.approx(c_track.raceline.curve.heading(0.0), abs=1e-3)


def write(tmp_path, text, name="track.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def circle_csv(n=60, r=5.0, w=1.0):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    lines = ["# x_m, y_m, w_tr_right_m, w_tr_left_m"]
    lines += [f"{r * np.cos(t):.4f},{r * np.sin(t):.4f},{w},{w}" for t in a]
    return "\n".join(lines) + "\n"


def test_min_curvature_line_on_a_circle_hugs_the_outer_edge(tmp_path):
    """On a circle the least-curvature line is the largest circle that fits: radius 5 + 1 - 0.3 m."""
    track = load_track("circle", centerline=write(tmp_path, circle_csv()))
    assert track.length == pytest.approx(2 * np.pi * 5.7, rel=0.005)


@pytest.mark.parametrize("text, message", [
    ("# x_m, y_m, w_tr_right_m, w_tr_left_m\n1,2,3\n", "expected 4"),
    ("# header\n" + "1,2,abc,1\n" * 5, "non-numeric"),
    ("# header\n" + "1,2,nan,1\n" * 5, "non-finite"),
    ("# header\n0,0,1,1\n1,0,1,1\n", "at least 4"),
])
def test_malformed_centerline_gives_clear_error(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(TrackFileError, match=message) as e:
        load_track("bad", centerline=path)
    assert str(path) in str(e.value)


def test_missing_file_names_the_file(tmp_path):
    with pytest.raises(TrackFileError, match="not found.*nope.csv"):
        load_track("x", centerline=tmp_path / "nope.csv")
    with pytest.raises(TrackFileError, match="unknown built-in track 'monza'"):
        load_track("monza")


def test_non_positive_width_is_rejected(tmp_path):
    text = circle_csv().replace(",1.0,1.0\n", ",0.0,1.0\n", 1)
    with pytest.raises(TrackFileError, match="widths must be > 0"):
        load_track("bad", centerline=write(tmp_path, text))


def test_open_track_is_rejected(tmp_path):
    a = np.linspace(0, np.pi, 40)
    text = "# x\n" + "".join(f"{5 * np.cos(t):.3f},{5 * np.sin(t):.3f},1,1\n" for t in a)
    with pytest.raises(TrackFileError, match="does not close"):
        load_track("open", centerline=write(tmp_path, text))


def test_self_intersecting_boundary_is_rejected(tmp_path):
    # a circle of radius 1.5 m with 2 m half-widths: the inner boundary folds over itself, too far to clip
    with pytest.raises(TrackFileError, match=r"left boundary folds over itself.*half-width 2\.00 m is 1\.3\d x the turn radius 1\.[45]"):
        load_track("tight", centerline=write(tmp_path, circle_csv(r=1.5, w=2.0)))
    # a figure-eight centreline crosses itself
    t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    text = "# x\n" + "".join(f"{6 * np.sin(a):.4f},{3 * np.sin(2 * a):.4f},0.5,0.5\n" for a in t)
    with pytest.raises(TrackFileError, match="intersects itself|boundaries cross"):
        load_track("eight", centerline=write(tmp_path, text))


def test_malformed_raceline_gives_clear_error(tmp_path):
    good = load_track("circle", centerline=write(tmp_path, circle_csv()))
    assert good.length > 0
    bad = write(tmp_path, "# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2\n0;0;0;0;0;1\n", "rl.csv")
    with pytest.raises(TrackFileError, match="expected 7"):
        load_track("circle", centerline=tmp_path / "track.csv", raceline=bad)


def test_unknown_tire_preset_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="unknown tire preset 'slicks'.*tpu.*turbo"):
        load_tires("slicks")
    own = tmp_path / "mine.yaml"
    own.write_text("name: mine\nmu: 0.9\nfront: {B: 5, C: 2, D: 0.6, E: 0.3}\nrear: {B: 15, C: 1.5, D: 0.6, E: 0}\n")
    assert load_tires(own).mu == 0.9
    (tmp_path / "broken.yaml").write_text("mu: 0.9\n")
    with pytest.raises(ValueError, match="broken.yaml.*need mu and front/rear"):
        load_tires(tmp_path / "broken.yaml")


def test_track_class_accepts_in_memory_tables():
    curve = ClosedCurve(np.array([[0, 0], [10, 0], [10, 6], [0, 6]], float), spacing=0.2)
    table = np.column_stack([curve.points, np.ones(len(curve.points)), np.ones(len(curve.points))])
    track = Track("box", table, generate_raceline(table, VelocityLimits(a_lat_max=6.0)))
    assert track.contains(*track.start_pose[:2])
