"""Leaving the track is not the end: from a spun or fast start off the track of a long generated
circuit, every raceline controller drives back onto the track and its raceline within a few metres
and seconds, and the recovery state machine does so for FTG and E2E (which cannot themselves)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import make_controller
from envs.monitor import RaceMonitor
from envs.sim import SimCar, SimEffects, VehicleParams, load_tires
from envs.world import make_track
from rl_env.factory import generated_track, group_config
from tests.test_rl_env import composed_env, recovery_time

VEH = VehicleParams()
TURBO = load_tires("turbo")
CIRCUIT = ("track=generated", "track.seed=0", "track.length=250")  # 254 m: 10 m/s straights into hairpins


@pytest.fixture(scope="module")
def circuit():
    return make_track(generated_track("0:250"), TURBO)


def starts(track) -> dict[str, float]:
    """Arc lengths of the raceline where a car typically leaves: the end of the fastest straight (braking
    into the next corner), the tightest corner, and mid-way between them."""
    s = track.raceline.s
    kappa = np.abs(track.raceline.curve.curvature(s))
    fast, tight = float(s[np.argmax(track.raceline.vx)]), float(s[np.argmax(kappa)])
    return {"end_of_straight": fast, "hairpin": tight, "between": 0.5 * (fast + tight)}


def off_track_pose(track, s: float, outside: float, turn: float) -> tuple[float, float, float]:
    """A pose ``outside`` metres beyond the boundary nearer to the raceline point at ``s`` (on its side),
    its heading ``turn`` rad from the raceline's."""
    left, right = track.boundaries_at(np.array([s]))
    x, y, heading, _ = track.raceline.curve.at(s)
    side = min((left[0], right[0]), key=lambda b: math.hypot(b[0] - x, b[1] - y))
    out = np.subtract(side, (x, y))
    out /= np.linalg.norm(out)
    px, py = np.asarray(side) + outside * out
    assert not track.contains(px, py)
    return float(px), float(py), heading + turn


def drive_back(track, controller, pose, speed: float, seconds: float = 15.0) -> tuple[float, float]:
    """(seconds until the car is on the track, within 0.5 m of the raceline and aligned with it; the farthest
    it got from the raceline on the way)."""
    car = SimCar(track, VEH, TURBO, SimEffects(), seed=0)
    car.place(pose, speed=speed)
    controller.reset()
    monitor = RaceMonitor(car, track)
    t0, worst = car.now(), 0.0
    while car.now() - t0 < seconds:
        tick = monitor.update()
        worst = max(worst, abs(tick.d))
        if tick.inside and abs(tick.d) < 0.5 and abs(tick.dpsi) < 0.3:
            return car.now() - t0, worst
        car.send(*controller(tick.state, None))
        car.advance_to(car.now() + 0.025)
    return math.inf, worst


@pytest.mark.parametrize("name", ["pp", "map"])
@pytest.mark.parametrize("where", ["end_of_straight", "hairpin", "between"])
@pytest.mark.parametrize("start", ["spun", "fast"])
def test_a_raceline_controller_drives_back_from_off_the_track(circuit, name, where, start):
    """Spun: 1 m beyond the wall, turned 140 degrees, at 3 m/s. Fast: 1 m beyond the wall, heading along the
    track at 8 m/s (left the track at speed). Back within 6 s, never more than 5 m from the raceline: no
    circling back at straight-line speed, no pursuit of a point on another part of the circuit."""
    ctrl = make_controller(group_config("controller", name), circuit, VEH, "turbo")
    turn, speed = (2.45, 3.0) if start == "spun" else (0.0, 8.0)
    pose = off_track_pose(circuit, starts(circuit)[where], outside=1.0, turn=turn)
    seconds, worst = drive_back(circuit, ctrl, pose, speed)
    assert seconds < 6.0, f"{name} not back on the line after {seconds} s (farthest {worst:.1f} m)"
    assert worst < 5.0


@pytest.mark.parametrize("overrides", [["controller=ftg"], ["controller=none", "mode=e2e"]], ids=["ftg", "e2e"])
def test_the_recovery_state_machine_drives_back_on_a_long_circuit(overrides):
    """FTG (reactive) and E2E (no base) hand a terminal to the recovery controller, which must realign a spun,
    off-track car on a long circuit well within max_recovery_time (20 s)."""
    env = composed_env(*CIRCUIT, *overrides)
    env.reset(seed=0)
    for where, s in starts(env.track).items():
        pose = off_track_pose(env.track, s, outside=1.0, turn=2.45)
        assert recovery_time(env, env.car, pose, speed=3.0) < 12.0, where
