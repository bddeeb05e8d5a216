"""The built-in lab tracks, modelled on the paper's (41 m C-track, 34 m Y-track), and their racelines.

``python -m envs.tracks.builtin`` regenerates ``data/<track>/centerline.csv`` from the control
points below and ``data/<track>/raceline_<tires>.csv`` for every tire preset, plus a PNG preview.
"""
from __future__ import annotations

import argparse

import numpy as np

from envs.sim.vehicle import TIRES_DIR, load_tires
from envs.tracks.curve import ClosedCurve
from envs.tracks.io import write_centerline, write_raceline
from envs.tracks.raceline import VelocityLimits, generate_raceline
from envs.tracks.track import DATA_DIR, Track

# Control points (x, y, total width) in driving order; the first point is the start/finish line.
LAYOUTS: dict[str, tuple[float, np.ndarray]] = {
    # A "C": long main straight, a hairpin at each tip of the C, a sweeping inner section.
    "c_track": (41.0, np.array([
        [0.0, 0.0, 2.0], [2.7, 0.0, 2.2], [5.3, 0.0, 2.2], [8.0, 0.0, 2.0], [9.4, 1.1, 1.7], [8.9, 2.6, 1.6],
        [7.5, 3.1, 1.6], [5.5, 3.1, 1.6], [4.3, 3.6, 1.5], [4.0, 4.6, 1.5], [4.6, 5.4, 1.6], [6.6, 5.6, 1.7],
        [8.3, 6.3, 1.7], [8.4, 7.9, 1.7], [6.9, 8.6, 1.8], [4.0, 8.6, 2.0], [1.2, 8.4, 2.0],
        [-0.8, 7.2, 2.0], [-1.6, 4.6, 2.0], [-1.4, 2.0, 2.0], [-0.9, 0.5, 2.0],
    ])),
    # A "Y": a main straight into a fork-shaped infield with two hairpins and an S.
    "y_track": (34.0, np.array([
        [0.0, 0.0, 1.9], [3.5, 0.0, 2.1], [6.5, 0.1, 2.0], [7.9, 1.5, 1.7], [6.9, 3.0, 1.6],
        [5.4, 3.5, 1.6], [4.8, 5.2, 1.5], [3.0, 6.6, 1.6], [1.2, 5.4, 1.5], [1.2, 3.9, 1.5],
        [0.2, 2.8, 1.6], [-1.5, 1.9, 1.8], [-1.3, 0.4, 1.8],
    ])),
}


def build_centerline(name: str) -> np.ndarray:
    """Smooth closed centreline with widths, scaled to the nominal length, 0.2 m point spacing."""
    length, ctrl = LAYOUTS[name]
    rough = ClosedCurve(ctrl[:, :2], spacing=0.05)
    scale = length / rough.length
    curve = ClosedCurve(ctrl[:, :2] * scale, spacing=0.2)
    s_ctrl = np.unwrap([curve.project(x, y)[0] for x, y in ctrl[:, :2] * scale], period=curve.length)
    s = curve.s_knots[:-1]
    width = np.interp(s, s_ctrl - s_ctrl[0], ctrl[:, 2], period=curve.length)
    xy = curve.points
    return np.column_stack([xy, 0.5 * width, 0.5 * width])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--tracks", nargs="*", default=list(LAYOUTS))
    ap.add_argument("--planning-margin", type=float, default=VelocityLimits.margin)
    args = ap.parse_args()
    presets = sorted(p.stem for p in TIRES_DIR.glob("*.yaml"))
    for name in args.tracks:
        out = DATA_DIR / name
        out.mkdir(parents=True, exist_ok=True)
        table = build_centerline(name)
        write_centerline(out / "centerline.csv", table)
        for preset in presets:
            tires = load_tires(preset)
            rl = generate_raceline(table, VelocityLimits(a_lat_max=tires.a_lat_max, margin=args.planning_margin))
            write_raceline(out / f"raceline_{preset}.csv", rl,
                           comment=f"{name}: minimum-curvature raceline, {preset} tires, planning margin {args.planning_margin}")
            track = Track(name, table, rl, source=str(out))
            print(f"{name} [{preset}]: raceline {track.length:.2f} m, v {rl.vx.min():.2f}-{rl.vx.max():.2f} m/s, "
                  f"ideal lap {np.sum(np.diff(np.append(rl.s, track.length)) / rl.vx):.2f} s")
        _preview(track, out / "preview.png")


def _preview(track: Track, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    for b in (track.left, track.right):
        ax.plot(*np.vstack([b, b[:1]]).T, "k-", lw=1)
    rl = track.raceline
    pts = rl.curve.position(rl.s)
    sc = ax.scatter(pts[:, 0], pts[:, 1], c=rl.vx, s=4, cmap="viridis")
    x, y, yaw = track.start_pose
    ax.arrow(x, y, 0.8 * np.cos(yaw), 0.8 * np.sin(yaw), width=0.08, color="r")
    fig.colorbar(sc, label="planned speed [m/s]")
    ax.set_aspect("equal")
    ax.set_title(f"{track.name}: {track.length:.1f} m")
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
