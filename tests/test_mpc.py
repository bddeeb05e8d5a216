"""MPC reference controller (controllers/mpc.py, controllers/mpc_model.py): model against the
simulator, clean laps, recovery through the soft boundary constraints, solver fallback, config."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

ca = pytest.importorskip("casadi", reason="casadi is not installed (pip install casadi): the MPC needs CasADi + IPOPT")

import controllers
from controllers.mpc import MPCController, MPCParams, SolveStats, build_mpc
from controllers.mpc_model import RacelineReference, frenet_dynamics, rk4_step
from envs.sim import SimCar, SimEffects, VehicleParams
from envs.sim import dynamics as dyn
from envs.sim.vehicle import P_AMAX, P_AMIN, param_vector
from pipeline.runs.protocol import drive

VEH = VehicleParams()
CONF = Path(__file__).resolve().parents[1] / "conf" / "controller" / "mpc.yaml"


def config() -> dict:
    return yaml.safe_load(CONF.read_text())


@pytest.fixture(scope="module")
def c_mpc(c_track):
    return build_mpc(config(), c_track, VEH, "turbo")


# --- the model -------------------------------------------------------------------------------
def sim_step(track, tires, x_frenet, a, delta, dt):
    """The simulator's pure dynamics from the same state with delta and a held (no servo lag, no speed loop)."""
    s, n, phi, vx, vy, r = x_frenet
    rl = track.raceline.curve
    px, py = rl.to_cartesian(s, n)
    x = dyn.new_state(px, py, float(rl.heading(s)) + phi, vx)
    x[dyn.VY], x[dyn.R], x[dyn.DELTA] = vy, r, delta
    p = param_vector(VEH, tires)
    p[P_AMAX] = p[P_AMIN] = a  # the P speed loop's output clipped to exactly a
    steps = round(dt / 0.005)
    dyn.integrate(x, delta, VEH.v_max, p, dt / steps, steps)  # steer command = delta: the servo holds it
    s1, n1, phi1 = track.raceline.frenet(x[dyn.X], x[dyn.Y], x[dyn.PSI], s)
    return np.array([s1, n1, phi1, x[dyn.VX], x[dyn.VY], x[dyn.R]])


@pytest.mark.parametrize("x0, u", [
    ([3.0, 0.10, 0.05, 6.5, 0.05, 0.4], (2.0, 0.05)),  # fast, on the straight
    ([12.0, -0.20, -0.10, 3.5, -0.10, 1.2], (-4.0, 0.30)),  # hairpin region, braking, large steering
    ([20.0, 0.30, 0.15, 5.0, 0.20, -1.5], (0.0, -0.20)),  # sliding, counter-steering
    ([30.0, 0.00, 0.00, 1.4, 0.00, 0.0], (5.0, 0.20)),  # kinematic/dynamic blend at low speed
])
def test_model_matches_simulator_one_step(c_track, turbo, x0, u):
    ref = RacelineReference(c_track)
    params = MPCParams()
    F = rk4_step(frenet_dynamics(VEH, turbo, ref.kappa_fn), params.dt, params.substeps)
    pred = np.array(F(x0, u)).ravel()
    truth = sim_step(c_track, turbo, x0, *u, params.dt)
    err = np.abs(pred - truth)
    # [s, n, phi, v_x, v_y, r]: the same model, so only integration errors (measured <= 2e-4, and 0.022 rad/s
    # of yaw rate in the stiff kinematic blend at 1.4 m/s: 2 RK4 steps against the simulator's 10)
    tol = np.array([1e-3, 1e-3, 1e-3, 2e-3, 2e-3, 0.03])
    assert np.all(err < tol), f"model - simulator after {params.dt} s: {pred - truth}"


# --- driving ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name, t_max", [("c_track", 9.3), ("y_track", 7.25)])
@pytest.mark.slow
def test_clean_flying_lap(request, turbo, name, t_max):
    track = request.getfixturevalue(name)
    ctrl = build_mpc(config(), track, VEH, "turbo")
    car = SimCar(track, VEH, turbo, SimEffects(), lidar=None, seed=0)
    trace = drive(car, ctrl, track, until=lambda laps: len(laps) >= 2, max_time=30.0)
    assert len(trace.laps) == 2
    flying = trace.laps[1]
    assert not flying.standing_start and flying.clean, f"violations: {[lap.violations for lap in trace.laps]}"
    assert flying.time < t_max
    assert ctrl.stats.failures <= 0.03 * ctrl.stats.solves, ctrl.stats.statuses  # measured ~1 % at the grip limit


@pytest.mark.parametrize("offset, dpsi, speed", [(0.6, 0.0, 3.0), (0.0, 0.8, 4.0)])
@pytest.mark.slow
def test_infeasible_start_recovers(c_track, c_mpc, turbo, offset, dpsi, speed):
    """0.6 m beyond the right boundary (the hard constraint would be infeasible), or a 0.8 rad heading error."""
    c_mpc.stats = SolveStats()
    s0 = 3.0
    curve = c_track.raceline.curve
    n0 = -(float(c_mpc.ref.w_right_fn(s0)) + offset) if offset else 0.0
    x, y = curve.to_cartesian(s0, n0)
    car = SimCar(c_track, VEH, turbo, SimEffects(), lidar=None, seed=1)
    car.reset((float(x), float(y), float(curve.heading(s0)) + dpsi), speed=speed)
    if offset:
        assert not c_track.contains(*car.rear_axle(car.truth()))
    trace = drive(car, c_mpc, c_track, until=lambda laps: False, max_time=4.0)
    a = trace.arrays()
    assert np.all(a["inside"][-80:]), "the car did not get back inside the track within 2 s"
    assert np.all(np.abs(a["d"][-40:]) < 0.3), "not back on the raceline"
    assert a["s"][-1] - s0 > 8.0 and np.mean(a["v"][-40:]) > 2.0, "the car stopped making progress"
    # the first ticks from such a state may hit the iteration cap (the shifted plan is used), then it converges
    # again, but for an odd solve at the cap as on a clean lap (which one depends on the machine's floating point)
    ok = np.array(c_mpc.stats.converged)
    assert ok.mean() > 0.8 and (~ok[-40:]).sum() <= 1, c_mpc.stats.statuses


def test_solver_failure_falls_back_to_shifted_plan(c_track, turbo):
    ctrl = MPCController(c_track, VEH, turbo, MPCParams())
    car = SimCar(c_track, VEH, turbo, SimEffects.none(), lidar=None)
    car.reset(speed=4.0)
    cmd = ctrl(car.state())
    _, U_prev = ctrl.last_plan

    def broken(**kwargs):
        raise RuntimeError("solver crashed")

    ctrl.solver = ctrl.cold_solver = broken  # the warm start and its cold retry both raise
    for _ in range(3):
        car.send(*cmd)
        car.advance_to(car.now() + 0.025)
        cmd = ctrl(car.state())
        assert np.all(np.isfinite(cmd))
    assert ctrl.stats.failures == 3 and ctrl.stats.statuses["exception"] == 6
    # three control periods (75 ms) into the previous plan: between its steps 1 and 2
    assert cmd[0] == pytest.approx(U_prev[1, 1])
    # after a horizon of failures it holds a cold guess, still without raising
    for _ in range(ctrl.p.horizon + 2):
        assert np.all(np.isfinite(ctrl(car.state())))


def test_iteration_cap_counts_as_failure(c_track, turbo):
    ctrl = MPCController(c_track, VEH, turbo, MPCParams(max_iter=1))
    car = SimCar(c_track, VEH, turbo, SimEffects.none(), lidar=None)
    car.reset(speed=4.0)
    steer, speed = ctrl(car.state())
    assert np.isfinite(steer) and np.isfinite(speed)
    assert ctrl.stats.failures == 1 and ctrl.stats.statuses.get("Maximum_Iterations_Exceeded") == 1


# --- configuration ---------------------------------------------------------------------------
def test_config_and_registry(c_track):
    cfg = config()
    assert cfg["name"] == "mpc"
    assert set(cfg) - {"name"} <= set(MPCParams.__dataclass_fields__)
    with pytest.raises(ValueError, match="unknown parameter.*'mpc': foo"):
        build_mpc({**cfg, "foo": 1}, c_track, VEH, "turbo")
    assert "mpc" in controllers.CONTROLLERS, "register the MPC builder as 'mpc' in controllers/__init__.py"
    assert isinstance(controllers.make_controller(cfg, c_track, VEH, "turbo"), MPCController)


def test_mpc_is_not_a_residual_base(monkeypatch):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from rl_env.factory import CONF_DIR, make_rl_env

    monkeypatch.setitem(controllers.CONTROLLERS, "mpc", build_mpc)  # independent of the registration test
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("train", overrides=["controller=mpc"]), resolve=True)
    assert cfg["controller"]["name"] == "mpc" and cfg["rl"]["mode"] == "residual"
    with pytest.raises(ValueError, match="MPC is a reference controller, not a residual base"):
        make_rl_env(cfg)
