"""Random closed race circuits, from a 30 m lab track to a 500 m 1:10 F1-like circuit, for training on many layouts.

A circuit is a sequence of segments in curvature space: a main straight, then corners (hairpins, medium
corners, fast sweepers, chicanes = two opposite arcs), each followed by a straight. The corners' angles
are scaled so that the heading turns once (+2 pi, counter-clockwise), and the straights' lengths close
the loop and meet the length (bounded linear least squares). Curvature steps are smoothed (clothoid-like
entries); a candidate that comes closer than its width + 1 m to another part of itself, or turns tighter
than its corner rule allows (``CORNERS``), is redrawn from the same seeded RNG. Widths vary smoothly; low-pass
lateral noise imitates a centreline from a SLAM map. ``python -m envs.tracks.generate --seed 3 --length 150 --out DIR``.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.optimize import lsq_linear
from scipy.spatial import cKDTree

from envs.tracks.io import write_centerline

SPACING = 0.2  # m between centreline points
WALL_GAP = 1.0  # m between the walls of neighbouring parts of the track (half of it inside the turns of CORNERS["standard"])
RADIUS_MARGIN = 0.2  # m added to the tightest design radius: room for the noise
NOISE_SIGMA = 1.0  # m, the Gaussian low-pass of the lateral noise
NOISE_KAPPA = 0.06  # 1/m, the most curvature the noise may add (larger noise is scaled down)
MAX_TRIES = 400
LENGTHS = (20.0, 2000.0)  # m, the lap lengths it draws
WIDTH_SCALES = (0.5, 1.5)  # the factors on the varying widths it takes


@dataclass(frozen=True)
class CornerRule:
    """How tight a circuit may turn. Hairpins have ``hairpin_30`` m of radius on a 30 m circuit (growing as
    length^0.33); the design's radii keep ``inner_gap`` + RADIUS_MARGIN inside the lap's widest (``design_half``
    "max") or mean ("mean") half-width; every point's radius is at least its own half-width + ``inner_gap``.
    A chicane's two arcs turn ``chicane_deg`` each, at ``chicane_r`` times the hairpin radius."""

    hairpin_30: float
    inner_gap: float
    design_half: str
    chicane_deg: tuple[float, float]
    chicane_r: tuple[float, float]


# A named rule, not free numbers: a circuit is (seed, length, width, noise, width_scale, corners), and a rule's
# numbers never change, so that every pool and every run's track stays the circuit it was (a new rule is a new name).
CORNERS = {
    "standard": CornerRule(1.5, 0.5 * WALL_GAP, "max", (30.0, 60.0), (1.2, 2.5)),  # every circuit until 2026-12-22
    # a lab track's corners: the C-track's raceline turns 115-121 degrees each way in an S at 1.2-1.4 m of radius,
    # its centreline at 1.14 m where the half-width is 0.75 m (0.39 m inside)
    "tight": CornerRule(1.0, 0.2, "mean", (90.0, 125.0), (0.9, 1.3)),
}


def generate_centerline(seed: int, length: float, width: float | None = None, noise: float = 0.02,
                        width_scale: float = 1.0, corners: str = "standard") -> np.ndarray:
    """(N, 4) centreline x, y, w_right, w_left (closed, last point not repeated) of a random circuit.

    ``width`` is the constant total width; None draws one that varies smoothly within 1.8-3.0 m, times
    ``width_scale`` (0.7: 1.26-2.1 m, a narrow lab track's; narrower tracks also allow tighter hairpins).
    ``corners`` names the rule of its tightest turns (``CORNERS``).
    """
    if not LENGTHS[0] <= length <= LENGTHS[1]:
        raise ValueError(f"length must be between {LENGTHS[0]:g} and {LENGTHS[1]:g} m, got {length:g}")
    if width is not None and not 1.0 <= width <= 6.0:
        raise ValueError(f"width must be a total track width between 1.0 and 6.0 m, got {width:g}")
    if not WIDTH_SCALES[0] <= width_scale <= WIDTH_SCALES[1]:
        raise ValueError(f"width_scale must be a factor between {WIDTH_SCALES[0]:g} and {WIDTH_SCALES[1]:g}, "
                         f"got {width_scale:g}")
    if width is not None and width_scale != 1.0:
        raise ValueError(f"width_scale scales the varying widths: give it with width null, not width {width:g}")
    if not noise >= 0.0:
        raise ValueError(f"noise must be >= 0 m, got {noise:g}")
    if corners not in CORNERS:
        raise ValueError(f"corners must be one of {', '.join(CORNERS)}, got {corners!r}")
    rule = CORNERS[corners]
    rng = np.random.default_rng(seed)
    n = max(int(round(length / SPACING)), 16)
    for _ in range(MAX_TRIES):
        wr, wl = _widths(rng, n, length, width, width_scale)
        half = np.maximum(wr, wl)
        floor = float(half.max() if rule.design_half == "max" else half.mean()) + rule.inner_gap + RADIUS_MARGIN
        segments = _design(rng, length, floor, rule)
        if segments is None:
            continue
        xy = _render(*segments, n)
        table = np.column_stack([xy + _slam_noise(rng, n, length / n, noise)[:, None] * _normals(xy), wr, wl])
        if _acceptable(table, rule.inner_gap):
            return table
    widths = "varying widths" if width is None else f"width {width:g} m"
    raise ValueError(f"no valid circuit for seed {seed}, length {length:g} m, {widths} in {MAX_TRIES} tries (too short for this width?)")


def _smooth(rng: np.random.Generator, n: int, sigma: float) -> np.ndarray:
    """Periodic low-pass noise with a Gaussian kernel of ``sigma`` samples, scaled to max |f| = 1."""
    f = gaussian_filter1d(rng.standard_normal(n), sigma, mode="wrap")
    return f / np.abs(f).max()


def _slam_noise(rng: np.random.Generator, n: int, ds: float, noise: float) -> np.ndarray:
    """Lateral offsets of std ``noise`` low-passed over NOISE_SIGMA, scaled down where their curvature would pass NOISE_KAPPA."""
    d = _smooth(rng, n, NOISE_SIGMA / ds)
    d *= noise / d.std()
    bend = np.abs(np.roll(d, 1) - 2.0 * d + np.roll(d, -1)).max() / ds**2
    return d * min(1.0, NOISE_KAPPA / bend) if bend > 0.0 else d


def _widths(rng: np.random.Generator, n: int, length: float, width: float | None,
            scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Right and left half-widths: constant ``width`` / 2, or a smooth total of 1.8-3.0 m times ``scale``, split 46-54 %."""
    if width is not None:
        return np.full(n, 0.5 * width), np.full(n, 0.5 * width)
    mean = np.interp(length, [30.0, 500.0], [2.1, 2.5]) + rng.uniform(-0.1, 0.1)
    total = scale * np.clip(mean + rng.uniform(0.1, 0.25) * _smooth(rng, n, 4.0 / SPACING), 1.8, 3.0)
    split = 0.5 + 0.04 * _smooth(rng, n, 4.0 / SPACING)
    return total * split, total * (1.0 - split)


def _design(rng: np.random.Generator, length: float, r_min: float,
            rule: CornerRule) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Segment curvatures and lengths (the main straight first) and the start's arc length, or None to redraw."""
    r_hp = max(r_min, rule.hairpin_30 * (length / 30.0) ** 0.33 * rng.uniform(1.0, 1.15))  # standard: 1.5 m (30 m) to 4 m (450 m)
    n_corners = int(rng.integers(3, 6)) + int(2 * np.log2(max(length / 30.0, 1.0)))
    kinds = rng.choice(4, size=n_corners, p=[0.25, 0.35, 0.2, 0.2])  # hairpin, corner, sweeper, chicane
    kinds[rng.integers(n_corners)] = 0
    corners = []  # (curvature, length) of each piece of each corner
    for kind in kinds:
        if kind == 0:
            corners.append([(1.0 / r_hp, np.radians(rng.uniform(150.0, 180.0)) * r_hp)])
        elif kind == 1:
            r = r_hp * rng.uniform(1.3, 3.0)
            corners.append([(1.0 / r, np.radians(rng.uniform(60.0, 120.0)) * r)])
        elif kind == 2:
            r = max(r_hp * rng.uniform(2.5, 5.0), length * rng.uniform(0.03, 0.08))
            corners.append([(1.0 / r, np.radians(rng.uniform(25.0, 80.0)) * r)])
        else:
            a, r, sign = np.radians(rng.uniform(*rule.chicane_deg)), r_hp * rng.uniform(*rule.chicane_r), rng.choice([-1.0, 1.0])
            corners.append([(sign / r, a * r), (0.0, rng.uniform(0.0, 0.5) * r), (-sign / r, a * r)])
    # right-handers until the net turn is near one revolution, then scale every arc to exactly 2 pi
    net = sum(k * ln for c in corners for k, ln in c)
    for i in rng.permutation(n_corners):
        (kc, lc), *more = corners[i]
        if not more and net - 2.0 * kc * lc > 2.0 * np.pi * 0.85:
            net -= 2.0 * kc * lc
            corners[i] = [(-kc, lc)]
    f = 2.0 * np.pi / net
    if not 0.75 <= f <= 1.3:
        return None
    pieces = [p for c in corners for p in [(0.0, 0.0), *c]]  # a straight before each corner: the main straight first
    free = np.cumsum([0] + [len(c) + 1 for c in corners[:-1]])  # where those straights are
    kappa, seg_len = np.array(pieces).T
    seg_len[kappa != 0.0] *= f
    main = rng.uniform(0.15, 0.25) * length
    rest = length - seg_len.sum() - main
    if rest < 0.5 * n_corners:
        return None
    s0 = np.concatenate([[main], rest * rng.dirichlet(np.ones(n_corners - 1))])
    # close the loop: sum of s_j u_j + fixed displacement = 0 and sum of s_j = the length left
    theta = np.concatenate([[0.0], np.cumsum(kappa * seg_len)[:-1]])
    end = theta + kappa * seg_len
    k = np.where(kappa == 0.0, 1.0, kappa)
    disp = np.where(kappa[:, None] == 0.0, seg_len[:, None] * np.stack([np.cos(theta), np.sin(theta)], 1),
                    np.stack([np.sin(end) - np.sin(theta), np.cos(theta) - np.cos(end)], 1) / k[:, None])
    u = np.stack([np.cos(theta[free]), np.sin(theta[free]), np.ones(n_corners)])
    b = np.concatenate([-disp.sum(axis=0), [length - seg_len.sum()]])
    lo = np.concatenate([[0.13 * length], np.full(n_corners - 1, 0.3)])
    hi = np.concatenate([[0.27 * length], np.full(n_corners - 1, 0.2 * length)])
    w = 1e3
    sol = lsq_linear(np.vstack([w * u, np.eye(n_corners)]), np.concatenate([w * b, s0]), bounds=(lo, hi))
    if np.abs(u @ sol.x - b).max() > 1e-3:
        return None
    seg_len[free] = sol.x
    return kappa, seg_len, 0.4 * sol.x[0]


def _render(kappa: np.ndarray, seg_len: np.ndarray, s_start: float, n: int) -> np.ndarray:
    """n points of the smoothed curvature profile, integrated, closed, starting at ``s_start`` on the main straight."""
    total = seg_len.sum()
    ds = total / n
    s = s_start + np.arange(n + 1) * ds
    heading = _heading(kappa, seg_len, s)
    k = gaussian_filter1d(np.diff(heading) / ds, np.clip(0.01 * total, 0.25, 1.5) / ds, mode="wrap")
    th = np.concatenate([[0.0], np.cumsum(k * ds)])
    mid = 0.5 * (th[:-1] + th[1:])
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum(ds * np.stack([np.cos(mid), np.sin(mid)], 1), axis=0)])
    return xy[:-1] - (np.arange(n) / n)[:, None] * xy[-1]  # the smoothing's small closing gap, spread along the lap


def _heading(kappa: np.ndarray, seg_len: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Heading of the unsmoothed profile at arc lengths s, continued past the end of the lap (+2 pi per lap)."""
    edges = np.concatenate([[0.0], np.cumsum(seg_len)])
    head = np.concatenate([[0.0], np.cumsum(kappa * seg_len)])
    laps = np.floor(s / edges[-1])
    return np.interp(s - laps * edges[-1], edges, head) + laps * head[-1]


def _normals(xy: np.ndarray) -> np.ndarray:
    t = np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)
    return np.stack([-t[:, 1], t[:, 0]], 1) / np.hypot(t[:, 0], t[:, 1])[:, None]


def _curvature(xy: np.ndarray) -> np.ndarray:
    """Menger curvature of each point and its two neighbours (closed polyline), left turns positive."""
    a, b = xy - np.roll(xy, 1, axis=0), np.roll(xy, -1, axis=0) - xy
    return 2.0 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) / (np.hypot(*a.T) * np.hypot(*b.T) * np.hypot(*(a + b).T))


def _acceptable(table: np.ndarray, inner_gap: float) -> bool:
    """Radius >= half-width + ``inner_gap`` everywhere; parts of the track that are not neighbours along it keep WALL_GAP."""
    xy, half = table[:, :2], np.maximum(table[:, 2], table[:, 3])
    if np.any(np.abs(_curvature(xy)) * (half + inner_gap) >= 1.0):
        return False
    n = len(xy)
    i, j = cKDTree(xy).query_pairs(2.0 * half.max() + WALL_GAP, output_type="ndarray").T
    need = half[i] + half[j] + WALL_GAP
    apart = np.minimum(np.abs(i - j), n - np.abs(i - j)) * np.hypot(*np.diff(xy, axis=0).T).mean()
    # within pi/2 * need along the track, a turn of radius need/2 (the tightest allowed) brings the track back to need
    return not np.any((np.hypot(*(xy[i] - xy[j]).T) < need) & (apart > 0.5 * np.pi * need))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--length", type=float, required=True, help="lap length [m], 20-2000")
    ap.add_argument("--width", type=float, default=None, help="constant total width [m], 1-6 (default: varying 1.8-3.0)")
    ap.add_argument("--width-scale", type=float, default=1.0, help="factor on the varying widths, 0.5-1.5")
    ap.add_argument("--noise", type=float, default=0.02, help="std of the smooth lateral noise [m]")
    ap.add_argument("--corners", choices=list(CORNERS), default="standard", help="the rule of its tightest turns")
    ap.add_argument("--out", type=Path, required=True, help="folder for centerline.csv and preview.png")
    args = ap.parse_args(argv)
    try:
        table = generate_centerline(args.seed, args.length, args.width, args.noise, args.width_scale, args.corners)
    except ValueError as e:
        ap.error(str(e))
    args.out.mkdir(parents=True, exist_ok=True)
    write_centerline(args.out / "centerline.csv", table)
    length = float(np.hypot(*np.diff(np.vstack([table[:, :2], table[:1, :2]]), axis=0).T).sum())
    _preview(table, args.out / "preview.png", f"seed {args.seed}: {length:.1f} m")
    w = table[:, 2] + table[:, 3]
    print(f"{args.out / 'centerline.csv'}: {length:.1f} m, min radius {1.0 / np.abs(_curvature(table[:, :2])).max():.2f} m, "
          f"width {w.min():.2f}-{w.max():.2f} m, {len(table)} points")


def _preview(table: np.ndarray, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xy, nrm = table[:, :2], _normals(table[:, :2])
    fig, ax = plt.subplots(figsize=(7, 7))
    for line, style in ((xy + table[:, 3:4] * nrm, "k-"), (xy - table[:, 2:3] * nrm, "k-"), (xy, "b--")):
        ax.plot(*np.vstack([line, line[:1]]).T, style, lw=0.8)
    ax.plot(*xy[0], "ro")
    ax.set_aspect("equal")
    ax.set_title(title)
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
