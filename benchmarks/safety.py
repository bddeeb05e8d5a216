"""Cost of the predictive safety filter (rl_env.safety) per RL step, and what it changes: MAP drives the
C-track in the simulator (all sim-to-real effects on) with uniform random residuals over the residual action
box, the filter is called at each 10 Hz RL step on the state estimate, and its residual is applied. The
same seeded residuals are also driven unfiltered, for the rear-axle violations it prevents.

    python -m benchmarks.safety [--steps 500] [--seed 0] [--json]
    python -m benchmarks.safety --steps 1500 --seeds 0 1 2 --horizon 0.8 --backup-speed 0   # a variant's violations
    python -m benchmarks.safety --steps 1200 --residual-scale 0 --budget-ms 100 [--margin 0.05]   # MAP alone
    python -m benchmarks.safety --heading-limit 0.5236   # with the heading filter's limit kept (safety.heading)
    python -m benchmarks.safety --steps 1500 --seeds 0 1 2 --hold   # with safety.hold
    python -m benchmarks.safety --steps 1500 --seeds 0 1 2 --last-resort longest   # with safety.last_resort

The filter is single-threaded (its rollouts are one compiled numba call each); the times are wall times per call.
"""
from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from controllers import make_controller
from envs.sim import SimCar, SimEffects, VehicleParams, load_tires
from envs.tracks import load_track
from rl_env.factory import group_config
from rl_env.safety import LAST_RESORTS, SafetyFilter

STEER_RESIDUAL, SPEED_RESIDUAL = 0.15, (-0.5, 2.0)  # the residual action box (conf/train.yaml's rl node)
TICK, TICKS_PER_STEP = 0.025, 4  # 40 Hz base, 10 Hz RL


def drive(steps: int, seed: int, filtered: bool, horizon: float = 1.2, backup_speed: float = SPEED_RESIDUAL[0],
          budget_s: float = 0.005, margin: float = 0.1, residual_scale: float = 1.0,
          heading_limit: float = math.inf, hold: bool = False, last_resort: str = "backup",
          clock=time.perf_counter) -> dict:
    """``steps`` RL steps of MAP + random residuals (times ``residual_scale``: 0 is MAP alone); a car that leaves
    the track is put back on the raceline. ``clock``: the filter's budget clock (the thread's CPU time: the violations
    do not depend on the machine's load)."""
    tires, vehicle = load_tires("turbo"), VehicleParams()
    track = load_track("c_track", tires=tires)
    base = make_controller(group_config("controller", "map"), track, vehicle, "turbo")  # the shipped, tuned MAP
    sf = (SafetyFilter(track, vehicle, tires, base, base, horizon=horizon, margin=margin, backup=(0.0, backup_speed),
                       budget_s=budget_s, hold=hold, last_resort=last_resort, clock=clock)
          if filtered else None)  # by default as in a run (conf/safety/model.yaml, the slowest speed residual)
    car = SimCar(track, vehicle, tires, SimEffects(), lidar=None, seed=seed)
    rng = np.random.default_rng(seed)
    costs, violations, t, last = [], 0, car.now(), None
    for _ in range(steps):
        residual = (residual_scale * STEER_RESIDUAL * rng.uniform(-1.0, 1.0), residual_scale * rng.uniform(*SPEED_RESIDUAL))
        if sf is not None:
            t0 = time.perf_counter()
            # as the RL env: with the command sent last
            residual = sf.filter(car.state(), residual, last, heading_limit=heading_limit).residual
            costs.append(time.perf_counter() - t0)
        for _ in range(TICKS_PER_STEP):
            steer, speed = base(car.state())
            last = (min(max(steer + residual[0], -vehicle.max_steer), vehicle.max_steer),
                    min(max(speed + residual[1], 0.0), vehicle.v_max))
            car.send(*last)
            t += TICK
            car.advance_to(t)
            if not track.contains(*car.rear_axle(car.truth())):
                violations += 1
                x, y, yaw, _ = track.raceline.curve.at(track.raceline.curve.project(car.truth().x, car.truth().y)[0])
                car.place((x, y, yaw), 2.0)
                base.reset()
                break
    out = {"violations": violations}
    if sf is not None:
        c = 1e3 * np.array(costs[1:])  # the first call includes one-off warm-up
        out |= {"median_ms": float(np.median(c)), "p99_ms": float(np.percentile(c, 99)), "max_ms": float(c.max()),
                "intervention_rate": sf.interventions / sf.steps, "fallback_rate": sf.fallbacks / sf.steps,
                "timeouts": sf.timeouts, "errors": sf.errors}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=500, help="RL steps (10 Hz: 500 = 50 s of driving)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seeds", type=int, nargs="*", help="several seeds: only the violations, summed (a generous budget of CPU time)")
    ap.add_argument("--horizon", type=float, default=1.2, help="s predicted")
    ap.add_argument("--backup-speed", type=float, default=SPEED_RESIDUAL[0], help="the fallback's speed residual [m/s]")
    ap.add_argument("--margin", type=float, default=0.1, help="m the rear axle keeps to both boundaries")
    ap.add_argument("--residual-scale", type=float, default=1.0, help="times the random residuals (0: MAP alone)")
    ap.add_argument("--budget-ms", type=float, default=5.0, help="compute per step (wall time; more: load-independent)")
    ap.add_argument("--heading-limit", type=float, default=math.inf,
                    help="rad: the heading filter's limit a safe prediction keeps too (safety.heading; default none)")
    ap.add_argument("--hold", action="store_true", help="safety.hold: the steering kept and braking, before the fallback")
    ap.add_argument("--last-resort", choices=LAST_RESORTS, default="backup",
                    help="safety.last_resort: where no candidate is safe, the fallback or the braking one kept longest")
    args = ap.parse_args()
    scale = args.residual_scale
    if args.seeds:
        kw = {"horizon": args.horizon, "backup_speed": args.backup_speed, "budget_s": 0.1, "margin": args.margin,
              "residual_scale": scale, "heading_limit": args.heading_limit, "hold": args.hold,
              "last_resort": args.last_resort}
        print(json.dumps({"steps": args.steps, "seeds": args.seeds, **kw,
                          # the thread's CPU time as the budget's clock, as in a simulated run: a loaded machine
                          # timed steps out and changed the count (1 violation instead of 0)
                          "violations": sum(drive(args.steps, s, True, clock=time.thread_time, **kw)["violations"]
                                            for s in args.seeds),
                          "violations_unfiltered": sum(drive(args.steps, s, False, residual_scale=scale)["violations"]
                                                       for s in args.seeds)}))
        return
    out = {"steps": args.steps, "seed": args.seed, "margin": args.margin, "residual_scale": scale,
           "heading_limit": args.heading_limit, "hold": args.hold, "last_resort": args.last_resort,
           **drive(args.steps, args.seed, filtered=True, horizon=args.horizon, backup_speed=args.backup_speed,
                   margin=args.margin, budget_s=args.budget_ms / 1000.0, residual_scale=scale,
                   heading_limit=args.heading_limit, hold=args.hold, last_resort=args.last_resort),
           "violations_unfiltered": drive(args.steps, args.seed, filtered=False, residual_scale=scale)["violations"]}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"safety filter over {args.steps} RL steps of MAP + {args.residual_scale:g} x random residuals (C-track, "
              f"margin {args.margin:g} m): "
              f"median {out['median_ms']:.2f} ms, p99 {out['p99_ms']:.2f} ms, max {out['max_ms']:.2f} ms per step; "
              f"interventions {100 * out['intervention_rate']:.1f} %, fallbacks {100 * out['fallback_rate']:.1f} %, "
              f"timeouts {out['timeouts']}; violations {out['violations']} filtered, {out['violations_unfiltered']} unfiltered")


if __name__ == "__main__":
    main()
