"""How much lap time a residual policy can gain from the grip margin alone, per track: the raceline's
planned lap at ``track.planning_margin`` (0.85) of the tires' grip against the same line planned at the full
grip, and the share of the lap the car spends at its top speed (``env.vehicle.v_max``), where more grip buys
nothing. A bound on the speed-profile part of the gain; a policy may also shorten the line.

    python -m pipeline.headroom [--tracks c_track y_track] [--generated 11:250 12:350 13:450] [--tires turbo]
"""
from __future__ import annotations

import argparse

import numpy as np

from envs.sim import load_tires
from envs.tracks.raceline import VelocityLimits, velocity_profile
from envs.tracks.track import Track
from envs.world import make_track
from rl_env.factory import generated_track, group_config


def headroom(track: Track, a_lat_max: float, margin: float, v_max: float) -> dict:
    """Planned lap times [s] at ``margin`` and at the full grip along ``track``'s raceline, their ratio, and the
    share of the planned lap at ``v_max``."""
    rl = track.raceline
    ds = float(np.mean(np.diff(rl.s)))
    kappa = rl.curve.curvature(rl.s)
    plan, _ = velocity_profile(kappa, ds, VelocityLimits(a_lat_max=a_lat_max, margin=margin, v_max=v_max))
    full, _ = velocity_profile(kappa, ds, VelocityLimits(a_lat_max=a_lat_max, margin=1.0, v_max=v_max))
    t_plan, t_full = float(np.sum(ds / plan)), float(np.sum(ds / full))
    return {"plan_s": t_plan, "full_grip_s": t_full, "gain": t_full / t_plan - 1.0,
            "top_speed_share": float(np.sum((ds / plan)[plan >= v_max - 0.05])) / t_plan}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tracks", nargs="*", default=["c_track", "y_track"], help="built-in tracks")
    ap.add_argument("--generated", nargs="*", default=["11:250", "12:350", "13:450"], metavar="SEED:LENGTH")
    ap.add_argument("--tires", default="turbo")
    args = ap.parse_args()
    tires = load_tires(args.tires)
    margin = group_config("track", "c_track")["planning_margin"]
    v_max = group_config("env", "sim")["vehicle"]["v_max"]
    specs = [group_config("track", t) for t in args.tracks]
    for spec in args.generated:
        try:
            specs.append(generated_track(spec))
        except ValueError as e:
            ap.error(f"--generated {e}")
    print(f"| track | length [m] | planned lap at {margin:.0%} grip [s] | at 100 % [s] | gain | lap at {v_max:g} m/s |")
    print("|---|---|---|---|---|---|")
    for spec in specs:
        track = make_track(spec, tires)
        h = headroom(track, tires.a_lat_max, margin, v_max)
        print(f"| {track.name} | {track.length:.0f} | {h['plan_s']:.2f} | {h['full_grip_s']:.2f} | {100 * h['gain']:+.1f} % | "
              f"{100 * h['top_speed_share']:.0f} % |")


if __name__ == "__main__":
    main()
