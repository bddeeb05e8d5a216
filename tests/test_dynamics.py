"""Physics checks of the single-track Pacejka model (envs/sim/dynamics.py)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from envs.sim import SimCar, SimEffects, VehicleParams, load_tires
from envs.sim import dynamics as dyn
from envs.sim.vehicle import G, param_vector

VEH = VehicleParams()


def steady(vx: float, steer: float, tires, vehicle=VEH, seconds: float = 3.0, dt: float = 0.005) -> np.ndarray:
    x = dyn.new_state(vx=vx)
    x[dyn.DELTA] = steer
    dyn.integrate(x, steer, vx, param_vector(vehicle, tires), dt, int(seconds / dt))
    return x


def test_steady_state_cornering_matches_linear_single_track(turbo):
    """At low lateral acceleration the yaw rate equals the analytic v*delta/(wb + K v^2)."""
    m, lf, lr = VEH.m, VEH.l_f, VEH.l_r
    wb = lf + lr
    # Cornering stiffness = slope of the magic formula at zero slip: mu * Fz * B * C * D.
    cf = turbo.mu * m * G * lr / wb * turbo.front.B * turbo.front.C * turbo.front.D
    cr = turbo.mu * m * G * lf / wb * turbo.rear.B * turbo.rear.C * turbo.rear.D
    K = m / wb * (lr / cf - lf / cr)  # understeer gradient [rad / (m/s^2)]
    for v, steer in [(3.0, 0.01), (4.0, 0.01), (6.0, 0.005)]:
        x = steady(v, steer, turbo)
        expected = x[dyn.VX] * steer / (wb + K * x[dyn.VX] ** 2)
        assert x[dyn.R] == pytest.approx(expected, rel=0.02), (v, steer)
        assert x[dyn.R] * x[dyn.VX] < 1.0  # still the linear regime


def test_saturation_beyond_grip_limit(turbo):
    """Full lock at speed: lateral acceleration stays at the tire limit, far below the kinematic demand."""
    limit = turbo.mu * G * max(turbo.front.D, turbo.rear.D)
    for v in (4.0, 6.0, 8.0):
        x = steady(v, VEH.max_steer, turbo)
        a_lat = x[dyn.R] * np.hypot(x[dyn.VX], x[dyn.VY])
        kinematic = x[dyn.VX] ** 2 * np.tan(VEH.max_steer) / VEH.wheelbase
        assert a_lat < 1.05 * limit
        assert a_lat < 0.5 * kinematic
        assert a_lat < 3 * G / 2  # no 3 g cornering, not even 1.5 g


def test_tpu_grips_less_than_turbo_with_a_different_curve(turbo):
    tpu = load_tires("tpu")

    def a_lat(tires, steer):
        """Steady-state lateral acceleration, or 0 where the car spins instead of settling."""
        x = steady(4.0, steer, tires)
        r = x[dyn.R]
        dyn.integrate(x, steer, 4.0, param_vector(VEH, tires), 0.005, 100)
        settled = abs(x[dyn.R] - r) < 1e-3
        return x[dyn.R] * np.hypot(x[dyn.VX], x[dyn.VY]) if settled else 0.0

    peak = [max(a_lat(t, d) for d in np.linspace(0.05, 0.3, 11)) for t in (turbo, tpu)]
    assert peak[1] < 0.85 * peak[0]
    # Not only a scaled mu: the normalised cornering curves peak at different slip angles.
    alpha = np.linspace(0.0, 0.5, 501)
    for axle in ("front", "rear"):
        peaks = [alpha[np.argmax([-dyn.pacejka(a, 1.0, *vars(getattr(t, axle)).values()) for a in alpha])] for t in (turbo, tpu)]
        assert peaks[1] > 1.2 * peaks[0], axle


def test_coasting_is_energy_free(turbo):
    """No drive force: straight coasting keeps kinetic energy, cornering only dissipates it."""
    coast = dataclasses.replace(VEH, speed_kp=0.0, load_transfer=False)
    p = param_vector(coast, turbo)

    def energy(x):
        return 0.5 * coast.m * (x[dyn.VX] ** 2 + x[dyn.VY] ** 2) + 0.5 * coast.I_z * x[dyn.R] ** 2

    x = dyn.new_state(vx=5.0)
    e0 = energy(x)
    dyn.integrate(x, 0.0, 0.0, p, 0.005, 2000)
    assert energy(x) == pytest.approx(e0, rel=1e-9)
    assert x[dyn.X] == pytest.approx(50.0, rel=1e-9)

    x = dyn.new_state(vx=5.0)
    e_prev = energy(x)
    for _ in range(200):
        dyn.integrate(x, 0.2, 0.0, p, 0.005, 5)
        e = energy(x)
        assert e <= e_prev + 1e-9
        e_prev = e


def test_rk4_step_is_stable_and_converged_at_8_mps(turbo):
    """The stiff rear tire at 8 m/s: 200 Hz RK4 matches a 2 kHz reference through a step steer."""
    p = param_vector(VEH, turbo)
    a, ref = dyn.new_state(vx=8.0), dyn.new_state(vx=8.0)
    for k in range(200):  # 1 s, alternating step steers
        steer = 0.1 if (k // 50) % 2 == 0 else -0.1
        dyn.integrate(a, steer, 8.0, p, 0.005, 1)
        dyn.integrate(ref, steer, 8.0, p, 0.0005, 10)
        assert abs(a[dyn.R] - ref[dyn.R]) < 1e-3
        assert abs(a[dyn.VY] - ref[dyn.VY]) < 1e-3
    assert np.hypot(a[dyn.X] - ref[dyn.X], a[dyn.Y] - ref[dyn.Y]) < 1e-3


def test_no_nan_over_10000_random_commands_with_standing_starts(c_track, turbo):
    car = SimCar(c_track, VEH, turbo, SimEffects(), lidar=None, seed=3)
    rng = np.random.default_rng(0)
    for i in range(10_000):
        if i % 500 == 0:
            car.reset()  # standing start
        steer = rng.uniform(-0.5, 0.5)
        speed = rng.choice([0.0, rng.uniform(-2.0, 10.0)])
        car.send(steer, speed)
        car.advance_to(car.now() + 0.025)
        assert np.all(np.isfinite(car.x))
    assert abs(car.steering_angle) <= VEH.max_steer + 1e-12


def test_actuator_limits(turbo, c_track):
    car = SimCar(c_track, VEH, turbo, SimEffects.none(), lidar=None)
    car.send(10.0, 0.0)
    car.advance_to(0.1)
    # steering rate limit 3.2 rad/s: after 0.1 s at most 0.32 rad; never beyond max_steer
    assert 0.3 < car.steering_angle <= 3.2 * 0.1 + 1e-9
    car.advance_to(1.0)
    assert car.steering_angle == pytest.approx(VEH.max_steer)
    car.send(0.0, 50.0)  # straight wheels for the longitudinal limits
    car.advance_to(1.5)
    v_prev = car.truth().v_x
    car.advance_to(1.6)
    assert (car.truth().v_x - v_prev) / 0.1 <= VEH.a_max + 1e-6
    car.advance_to(6.0)
    assert car.truth().v_x == pytest.approx(VEH.v_max, abs=0.01)
    car.send(0.0, 0.0)
    v_prev = car.truth().v_x
    car.advance_to(6.1)
    assert (v_prev - car.truth().v_x) / 0.1 <= -VEH.a_min + 1e-6
