"""The simulated car behind the Car port: estimate vs truth, delay, randomisation, laps."""
from __future__ import annotations

import numpy as np
import pytest

from envs.laps import LapCounter
from envs.sim import SimCar, SimEffects, VehicleParams
from envs.sim import dynamics as dyn


def test_estimate_is_noisy_truth(c_track, turbo):
    car = SimCar(c_track, VehicleParams(), turbo, SimEffects(), seed=0)
    car.send(0.0, 3.0)
    errs = []
    for k in range(200):
        car.advance_to((k + 1) * 0.025)
        est, true = car.state(), car.truth()
        assert est.t == true.t == pytest.approx((k + 1) * 0.025)
        errs.append([est.x - true.x, est.v_x - true.v_x, est.yaw_rate - true.yaw_rate])
    std = np.std(errs, axis=0)
    assert std == pytest.approx([0.01, 0.03, 0.03], rel=0.25)
    # the same instant gives the same estimate (one estimator sample per time stamp)
    assert car.state() is car.state()


def test_actuation_delay(c_track, turbo):
    eff = SimEffects.none()
    delayed = SimCar(c_track, VehicleParams(), turbo, SimEffects(**{**vars(eff), "actuation_delay": 0.04}), lidar=None)
    car = SimCar(c_track, VehicleParams(), turbo, eff, lidar=None)
    for c in (car, delayed):
        c.send(0.3, 0.0)
        c.advance_to(0.035)
    assert car.steering_angle > 0.05
    assert delayed.steering_angle == 0.0  # nothing yet, the command is still in the pipe
    delayed.advance_to(0.06)
    assert delayed.steering_angle > 0.0


def test_per_episode_randomisation(c_track, turbo):
    car = SimCar(c_track, VehicleParams(), turbo, SimEffects(randomize_mu=0.1, randomize_delay=0.01), lidar=None, seed=0)
    mus, delays = set(), set()
    for _ in range(10):
        car.reset()
        mus.add(round(car.params[5], 6))
        delays.add(car.delay_steps)
    assert len(mus) > 5 and all(0.9 * turbo.mu <= m <= 1.1 * turbo.mu for m in mus)
    assert len(delays) > 1


def test_non_finite_command_is_rejected(c_track):
    car = SimCar(c_track, lidar=None)
    with pytest.raises(ValueError, match="non-finite command"):
        car.send(float("nan"), 1.0)


def test_constant_speed_lap_time_matches_lap_length(c_track):
    """A point moving along the raceline at 2 m/s: one lap is length / 2 s (timer interpolates the line)."""
    L = c_track.length
    laps = LapCounter(L, 0.0, 0.0, speed=2.0)
    done = []
    t = 0.0
    while len(done) < 3:
        t += 0.025
        lap = laps.update(t, (2.0 * t) % L, True, 2.0)
        if lap:
            done.append(lap)
    assert [lap.time for lap in done] == pytest.approx([L / 2.0] * 3, abs=1e-6)


def test_constant_speed_lap_on_the_simulated_car(c_track, turbo):
    """The real loop: PP at a constant 2 m/s; the lap takes the driven length / 2 m/s."""
    from controllers.pure_pursuit import PurePursuit
    from envs.tracks.track import Raceline
    from pipeline.runs.protocol import drive

    rl = c_track.raceline
    slow = Raceline(rl.curve, rl.s, np.full_like(rl.vx, 2.0), np.zeros_like(rl.ax))
    car = SimCar(c_track, VehicleParams(), turbo, SimEffects.none(), lidar=None)
    car.reset(speed=2.0)
    car.x[dyn.DELTA] = 0.0
    trace = drive(car, PurePursuit(slow), c_track, until=lambda laps: len(laps) >= 2, max_time=60.0)
    lap = trace.laps[1]
    assert lap.clean
    assert lap.time == pytest.approx(c_track.length / 2.0, rel=0.01)


def test_lap_counter_seam_backwards_and_violations():
    laps = LapCounter(10.0, 0.0, 9.5, speed=3.0)  # just behind the line: an out-lap first
    assert laps.update(0.1, 9.9, True, 3.0) is None
    assert laps.update(0.2, 0.1, True, 3.0) is None  # crossing the line starts the first timed lap at t = 0.15
    # reverse over the line and forward again: no lap is counted
    assert laps.update(0.3, 9.8, True, 1.0) is None
    assert laps.update(0.4, 0.2, True, 1.0) is None
    s, t, done = 0.2, 0.4, []
    outside = {30, 31, 32, 60}
    for k in range(200):
        t += 0.1
        s = (s + 0.1) % 10.0
        lap = laps.update(t, s, k not in outside, 2.0)
        if lap:
            done.append(lap)
    assert [lap.index for lap in done] == [0, 1]
    assert done[0].t_start == pytest.approx(0.15)
    assert done[0].time == pytest.approx(10.2 - 0.15, abs=1e-6)  # line again at t = 0.4 + 9.8 s, reversing included
    assert done[0].violations == 2 and not done[0].clean  # two separate excursions
    assert done[1].clean and done[1].time == pytest.approx(10.0, abs=1e-6)


def test_realtime_simulator_follows_the_wall_clock(c_track):
    import time

    car = SimCar(c_track, lidar=None, realtime=True)
    t0 = time.monotonic()
    car.send(0.0, 1.0)
    for k in range(1, 9):
        car.advance_to(0.025 * k)
    assert time.monotonic() - t0 == pytest.approx(0.2, abs=0.05)


def test_the_port_declares_optional_capabilities(c_track):
    """Optional features are part of the port, declared per car (no hasattr probing): a simulator can
    be teleported (seed, reset, place); a bare port car cannot, and ignores a halt condition."""
    from envs.car import Car
    from envs.ros.car import RosCar

    class Bare(Car):
        def now(self):
            return 0.0

        def state(self):
            raise NotImplementedError

        def scan(self):
            return None

        def send(self, steer, speed):
            pass

        def advance_to(self, t):
            pass

    sim, bare = SimCar(c_track, lidar=None), Bare()
    assert sim.can_teleport and not bare.can_teleport and not RosCar.can_teleport
    for call in (lambda: bare.seed(0), lambda: bare.reset(), lambda: bare.place((0.0, 0.0, 0.0))):
        with pytest.raises(NotImplementedError, match="can_teleport is False"):
            call()
    sim.place((1.0, 2.0, 0.5), speed=1.0)
    assert (sim.truth().x, sim.truth().y, sim.truth().yaw) == pytest.approx((1.0, 2.0, 0.5))
    polled = []
    for car in (sim, bare):
        car.halt_when(lambda: polled.append(1) or "stop")  # no watchdog: never polled
    assert polled == []
    assert RosCar.halt_when is not Car.halt_when  # the real car stops itself
