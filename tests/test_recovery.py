"""The recovery after a terminal must not crash the car itself: yaw-rate feedback on its steering, braking short
of the tires' limit, and fewer recoveries that leave the track than without them."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from benchmarks.recovery import run as random_action_recoveries
from controllers.base import Controller
from controllers.recovery import YawRateFeedback
from envs.car import CarState
from tests.test_rl_env import RL, VEH, Constant, make

WHEELBASE = VEH.wheelbase  # the default car's (envs.sim.VehicleParams)


def state(v_x: float, yaw_rate: float) -> CarState:
    return CarState(0.0, 0.0, 0.0, 0.0, v_x, 0.0, yaw_rate)


def test_the_yaw_rate_loop_counter_steers_a_car_that_rotates_faster_than_its_steering_asks():
    inner: Controller = Constant(0.1, 3.0)
    loop = YawRateFeedback(inner, WHEELBASE, gain=2.0)
    asked = 5.0 * math.tan(0.1) / WHEELBASE  # the yaw rate 0.1 rad asks for at 5 m/s without slip
    assert loop(state(5.0, asked)) == pytest.approx((0.1, 3.0))  # as asked: unchanged
    spinning, steer_in = loop(state(5.0, asked + 2.0))[0], loop(state(5.0, asked - 1.0))[0]
    assert spinning < 0.0 < 0.1 < steer_in  # a spin starting is caught with counter-steer; understeer gets more
    assert loop(state(0.5, asked + 2.0)) == pytest.approx((0.1, 3.0))  # rolling without slip: the loop is off
    assert YawRateFeedback(inner, WHEELBASE, gain=0.0)(state(5.0, asked + 2.0)) == pytest.approx((0.1, 3.0))
    with pytest.raises(ValueError, match="wheelbase"):
        YawRateFeedback(inner, 0.0, gain=2.0)


def test_the_recovery_brakes_from_speed_without_locking_to_its_speed_cap(c_track, turbo):
    """A car that leaves the track at 8 m/s: the recovery's speed commands step down from the car's speed, at most
    rl.recovery_brake_step below it, instead of jumping to rl.recovery_speed_max (full braking)."""
    cfg = dataclasses.replace(RL, recovery_brake_step=0.5, max_recovery_time=4.0)
    env, car = make(c_track, turbo, base=Constant(0.0, 8.0), cfg=cfg)
    env.reset()
    s = env._tick.s
    x, y, heading, _ = c_track.raceline.curve.at(s)
    nx, ny = -math.sin(heading), math.cos(heading)
    car.place((x + 3.0 * nx, y + 3.0 * ny, heading), speed=8.0)  # off the track, straight on at 8 m/s
    assert env.step(np.zeros(2))[2]
    car.sent.clear()
    env.reset()  # the recovery drives (and gives up after max_recovery_time: the Constant base never turns back)
    speeds = [v for _, v in car.sent]
    assert speeds[0] > 7.0  # not 3 m/s at once
    assert min(speeds) == pytest.approx(RL.recovery_speed_max)  # it does brake to the cap
    assert all(b >= a - 0.5 - 0.3 for a, b in zip(speeds, speeds[1:]))  # steps of ~0.5 m/s per 40 Hz tick at most


@pytest.mark.slow
def test_fewer_recoveries_leave_the_track_with_the_yaw_rate_loop_and_gentle_braking():
    """Random actions on the C-track (3 x 2000 steps, seeded: deterministic): the recovery of conf/train.yaml leaves
    the track after at most 75 % as many terminals as the recovery before it (no yaw-rate loop, full braking)."""
    old = ["rl.recovery_yaw_gain=0", "rl.recovery_brake_step=1000"]
    before = sum(random_action_recoveries(old, seed, 2000)["left_track"] for seed in (10, 11, 12))
    now = sum(random_action_recoveries([], seed, 2000)["left_track"] for seed in (10, 11, 12))
    assert now <= 0.75 * before, (now, before)
