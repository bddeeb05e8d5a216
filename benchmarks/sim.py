"""Simulator speed on one core: physics steps/s, RL steps/s (100 ms of driving with a 40 Hz
controller, one LiDAR scan and a Frenet projection), LiDAR scans/s.

    python -m benchmarks.sim [--json] [--repeats 5]

Medians over repeats; pin to one core with ``taskset -c 0`` for the numbers in BENCHMARKS.md.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from controllers import make_controller
from envs.sim import SimCar, SimEffects, VehicleParams, load_tires
from envs.sim import dynamics as dyn
from envs.sim.vehicle import param_vector
from envs.tracks import load_track


def _rate(fn, n: int, repeats: int) -> float:
    fn(max(n // 10, 1))  # warm-up (JIT, caches)
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn(n)
        rates.append(n / (time.perf_counter() - t))
    return float(np.median(rates))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--track", default="c_track")
    args = ap.parse_args()

    tires = load_tires("turbo")
    track = load_track(args.track, tires=tires)
    vehicle = VehicleParams()
    car = SimCar(track, vehicle, tires, SimEffects())
    ctrl = make_controller({"name": "map"}, track, vehicle, tires.name)
    p = param_vector(vehicle, tires)
    x = dyn.new_state(vx=5.0)

    def physics(n):
        for _ in range(n):
            dyn.integrate(x, 0.05, 5.0, p, car.dt, 1)

    def rl_steps(n):
        for _ in range(n):
            for _ in range(4):  # 40 Hz controller inside one 10 Hz RL step
                car.send(*ctrl(car.state()))
                car.advance_to(car.now() + 0.025)
            car.scan()
            st = car.state()
            track.raceline.frenet(st.x, st.y, st.yaw, None)
            if not track.contains(st.x, st.y):
                car.reset()
                ctrl.reset()

    def scans(n):
        pose = track.start_pose
        for i in range(n):
            car.lidar.scan(pose[0], pose[1], pose[2] + 1e-3 * i)

    result = {
        "physics_steps_per_s": _rate(physics, 20000, args.repeats),
        "rl_steps_per_s": _rate(rl_steps, 1000, args.repeats),
        "scans_per_s": _rate(scans, 2000, args.repeats),
        "physics_dt_s": car.dt,
        "lidar_beams": car.lidar.cfg.n_beams,
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(f"physics steps/s ({1 / car.dt:.0f} Hz RK4): {result['physics_steps_per_s']:,.0f}")
        print(f"RL steps/s (100 ms: 4 MAP ticks, 1 scan, Frenet): {result['rl_steps_per_s']:,.0f}")
        print(f"LiDAR scans/s ({car.lidar.cfg.n_beams} beams): {result['scans_per_s']:,.0f}")


if __name__ == "__main__":
    main()
