"""Whether a track lies inside the pool a pretrained checkpoint learnt on: its length, tightest raceline
radius and narrowest and widest width beside the range of the pool's circuits (rebuilt from the checkpoint's
provenance), and the share of its raceline that turns tighter than any circuit of the pool. A generalist is
at its weakest zero-shot where a track leaves that range (the C-track's corners: docs/generalist.md); such a
track wants a pool that covers it (``pipeline.pretrain pretrain.tracks...``) or fine-tuning on board.

    python -m pipeline.coverage [--checkpoint pretrained/map_turbo.pt] [--tracks c_track y_track]
                                [--generated 11:250] [--centerline my_track/centerline.csv]
"""
from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs.tracks.track import Track
from envs.world import ConfigError, make_tires, make_track
from rl_env.domains import pool_of_config
from rl_env.factory import generated_track, group_config


@dataclass(frozen=True)
class Shape:
    """What a track asks of a racing policy: lap length, corner radii along the raceline, track width."""
    name: str
    length: float        # m, centreline
    kappa: np.ndarray    # 1/m, |curvature| of the raceline at its knots
    width_min: float     # m, total width
    width_max: float

    @property
    def radius_min(self) -> float:
        return float(1.0 / self.kappa.max())


def shape(track: Track) -> Shape:
    rl = track.raceline
    width = track.w_left + track.w_right
    return Shape(track.name, track.length, np.abs(rl.curve.curvature(rl.s)), float(width.min()), float(width.max()))


def pool_of(checkpoint: Path) -> tuple[list[dict], dict]:
    """The track configs a checkpoint was pretrained on and its tires config, from ``<checkpoint>.provenance.json``
    (an exported checkpoint) or the run directory's ``provenance.json`` (``<run>/learner/checkpoint.pt``)."""
    candidates = [checkpoint.with_suffix(".provenance.json"), checkpoint.parent.parent / "provenance.json"]
    found = next((p for p in candidates if p.is_file()), None)
    if found is None:
        raise ConfigError(f"{checkpoint}: no provenance found ({' or '.join(map(str, candidates))}); "
                          "only pipeline.pretrain checkpoints have a pool")
    cfg = json.loads(found.read_text())["config"]
    return pool_of_config(cfg["pretrain"]["tracks"]), cfg["tires"]


@dataclass(frozen=True)
class PoolRange:
    """The range of the pool's shapes."""
    shortest: float
    longest: float
    tightest: float  # m, the smallest raceline radius of any circuit
    narrowest: float
    widest: float

    @classmethod
    def of(cls, pool: list[Shape]) -> "PoolRange":
        return cls(min(p.length for p in pool), max(p.length for p in pool), min(p.radius_min for p in pool),
                   min(p.width_min for p in pool), max(p.width_max for p in pool))


def outside(s: Shape, r: PoolRange) -> list[str]:
    """Where ``s`` leaves the pool's range, one phrase each (empty: inside on every measure)."""
    notes = []
    if s.radius_min < r.tightest:
        ds = np.mean(s.kappa > 1.0 / r.tightest)
        notes.append(f"raceline radius {s.radius_min:.2f} m < the pool's tightest {r.tightest:.2f} m "
                     f"({100 * ds:.0f} % of the raceline tighter)")
    if s.width_min < r.narrowest:
        notes.append(f"width {s.width_min:.2f} m < the pool's narrowest {r.narrowest:.2f} m")
    if s.width_max > r.widest:
        notes.append(f"width {s.width_max:.2f} m > the pool's widest {r.widest:.2f} m")
    if not r.shortest <= s.length <= r.longest:
        notes.append(f"length {s.length:.0f} m outside the pool's {r.shortest:.0f}-{r.longest:.0f} m")
    return notes


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", type=Path, default=Path("pretrained/map_turbo.pt"))
    ap.add_argument("--tracks", nargs="*", default=["c_track", "y_track"], help="built-in tracks")
    ap.add_argument("--generated", nargs="*", default=[], metavar="SEED:LENGTH")
    ap.add_argument("--centerline", nargs="*", default=[], type=Path, help="your own tracks' centreline files")
    args = ap.parse_args(argv)
    try:
        pool_cfgs, tires_cfg = pool_of(args.checkpoint)
        specs = [group_config("track", t) for t in args.tracks]
        specs += [generated_track(g) for g in args.generated]
        specs += [{**group_config("track", "custom"), "name": c.parent.name or c.stem, "centerline": str(c)} for c in args.centerline]
        tires = make_tires(tires_cfg)
        r = PoolRange.of([shape(make_track(c, tires)) for c in pool_cfgs])
        tracks = [shape(make_track(c, tires)) for c in specs]
    except (ValueError, OSError) as e:  # ConfigError is a ValueError
        ap.error(str(e))
    print(f"pool of {args.checkpoint}: {len(pool_cfgs)} tracks, {r.shortest:.0f}-{r.longest:.0f} m, "
          f"tightest raceline radius {r.tightest:.2f} m, width {r.narrowest:.2f}-{r.widest:.2f} m")
    print("| track | length [m] | tightest raceline radius [m] | width [m] | against the pool |")
    print("|---|---|---|---|---|")
    for s in tracks:
        verdict = "; ".join(outside(s, r)) or "inside"
        print(f"| {s.name} | {s.length:.0f} | {s.radius_min:.2f} | {s.width_min:.2f}-{s.width_max:.2f} | {verdict} |")


if __name__ == "__main__":
    main()
