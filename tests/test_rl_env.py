"""The racing RL env: action composition, observation, reward, terminals, curricula, state machine."""
from __future__ import annotations

import csv
import dataclasses
import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from controllers import make_controller
from controllers.base import Controller
from envs.car import Car
from envs.sim import SimCar, SimEffects, VehicleParams
from envs.sim import dynamics as dyn
from rl_env.env import Curricula, EventLog, RacingEnv, RLConfig
from rl_env.factory import default_config, make_rl_config

VEH = VehicleParams()

RL = make_rl_config(default_config()["rl"])  # the paper's values, from conf/train.yaml


class Constant(Controller):
    """A stub base controller with a fixed command."""

    def __init__(self, steer: float, speed: float):
        self.cmd = (steer, speed)

    def compute(self, state, scan):
        return self.cmd


class RecordingCar(SimCar):
    def send(self, steer, speed):
        self.sent.append((steer, speed))
        super().send(steer, speed)


def make(c_track, turbo, base=None, cfg=RL, effects=SimEffects.none(), **kw):
    car = RecordingCar(c_track, VEH, turbo, effects, lidar=None)
    car.sent = []
    base = base or make_controller({"name": "map"}, c_track, VEH, "turbo")
    return RacingEnv(car, c_track, base, base, cfg, **kw), car


def test_gymnasium_check_env(c_track, turbo):
    env, _ = make(c_track, turbo, effects=SimEffects())
    check_env(env, skip_render_check=True)


def test_observation_layout_and_size(c_track, turbo):
    env, car = make(c_track, turbo)
    obs, _ = env.reset()
    assert obs.shape == (129,) and obs.dtype == np.float32
    env_e2e, _ = make(c_track, turbo, cfg=dataclasses.replace(RL, mode="e2e"))
    assert env_e2e.reset()[0].shape == (127,)
    # the first raceline point is 0.3 m straight ahead of a car on the raceline, in units of the 6 m horizon
    line = obs[9:9 + 40].reshape(20, 2)
    assert line[0] == pytest.approx([0.3 / 6.0, 0.0], abs=0.01)
    assert line[-1, 0] == pytest.approx(1.0, abs=0.1)  # ~6 m ahead along the line
    left, right = obs[49:89].reshape(20, 2), obs[89:129].reshape(20, 2)
    assert np.all(left[:, 1] > line[:, 1]) and np.all(right[:, 1] < line[:, 1])


def test_residual_is_added_to_every_base_command_within_bounds(c_track, turbo):
    env, car = make(c_track, turbo, base=Constant(0.1, 3.0))
    env.reset()
    car.sent.clear()
    env.step(np.array([1.0, 1.0]))  # the residual's upper bounds: +0.15 rad, +2 m/s
    assert len(car.sent) == 4  # 40 Hz base ticks inside one 10 Hz RL step
    assert all(s == pytest.approx((0.25, 5.0)) for s in car.sent)
    car.sent.clear()
    env.step(np.array([-1.0, -1.0]))
    assert all(s == pytest.approx((-0.05, 2.5)) for s in car.sent)
    car.sent.clear()
    env.step(np.array([5.0, -7.0]))  # out-of-range actions are clipped to [-1, 1]
    assert all(s == pytest.approx((0.25, 2.5)) for s in car.sent)
    # the final command is clipped to the actuator limits
    env2, car2 = make(c_track, turbo, base=Constant(0.4, 9.5))
    env2.reset()
    car2.sent.clear()
    env2.step(np.array([1.0, 1.0]))
    assert all(s == pytest.approx((0.4189, 10.0)) for s in car2.sent)


def test_e2e_action_uses_the_speed_curriculum(c_track, turbo):
    env, car = make(c_track, turbo, cfg=dataclasses.replace(RL, mode="e2e"))
    env.reset()
    assert env.command(np.array([1.0, 1.0])) == pytest.approx((0.42, 1.0))  # alpha starts at 1 m/s
    assert env.command(np.array([-1.0, -1.0])) == pytest.approx((-0.42, 0.5))
    env.curricula.alpha = 4.0
    assert env.command(np.array([0.0, 0.0])) == pytest.approx((0.0, 2.25))


def test_reward_is_lambda_times_progress(c_track, turbo):
    env, car = make(c_track, turbo)
    env.reset()
    for _ in range(20):
        s0 = env._tick.s
        _, r, term, trunc, _ = env.step(np.zeros(2))
        ds = (env._tick.s - s0) % c_track.length
        assert not term and not trunc
        assert r == pytest.approx(10.0 * ds, rel=1e-6)
    assert r > 2.0  # moving: > 0.2 m per 100 ms


def test_violation_is_terminal_with_penalty_then_recovery_starts_a_new_episode(c_track, turbo):
    env, car = make(c_track, turbo)
    env.reset()
    for _ in range(15):
        env.step(np.zeros(2))
    # inject a violation: put the car 0.3 m beyond the left boundary abeam its position
    st = car.truth()
    left, _ = c_track.boundaries_at(np.array([env._tick.s]))
    n = c_track.raceline.curve.normal(env._tick.s)
    car.x[dyn.X], car.x[dyn.Y] = left[0] + 0.3 * n
    assert not c_track.contains(*car.rear_axle(car.truth()))
    psi0 = env.curricula.psi_filter = 0.8
    _, r, term, _, info = env.step(np.zeros(2))
    assert term and r == -10.0 and info["violation"]
    assert env.monitor.laps._agent_violations == 1  # the agent's, for E2E's speed curriculum
    assert env.curricula.psi_filter == pytest.approx(psi0 - 0.05)
    steps, t0 = env.env_steps, car.now()
    obs, _ = env.reset()  # the base controller drives back; no RL steps meanwhile
    assert env.env_steps == steps
    assert car.now() > t0 and car.truth().v_x > 0.5  # the car kept driving
    assert env._tick.inside and abs(env._tick.dpsi) < 0.2 and abs(env._tick.d) < 0.4
    assert st.v_x > 1.0


def recovery_time(env: RacingEnv, car, pose: tuple[float, float, float], speed: float) -> float:
    """Put the car at ``pose`` (a terminal there), let the recovery drive back; its duration [s],
    once the car is realigned (inside, on the raceline, its heading)."""
    car.place(pose, speed=speed)
    assert env.step(np.zeros(2))[2]
    t0 = car.now()
    env.reset()
    assert env._tick.inside and abs(env._tick.dpsi) < 0.2 and abs(env._tick.d) < 0.4
    return car.now() - t0


@pytest.mark.parametrize("base", ["pp", "map"])
def test_recovery_turns_a_spun_car_around(c_track, turbo, base):
    """A car facing the wrong way has its look-ahead point behind it: the recovery must turn it
    around and realign it, not drive it away (on a car over ROS a failed recovery ends the run)."""
    env, car = make(c_track, turbo, base=make_controller({"name": base}, c_track, VEH, "turbo"))
    env.reset()
    for _ in range(10):
        env.step(np.zeros(2))
    s = env._tick.s  # 1 m right of the raceline, turned 137 degrees clockwise (its point behind, left), 3 m/s
    x, y = c_track.raceline.curve.to_cartesian(s, -1.0)
    # well within max_recovery_time (20 s): the car was not put back
    assert recovery_time(env, car, (x, y, c_track.raceline.curve.at(s)[2] - 2.4), speed=3.0) < 12.0


def composed_env(*overrides: str) -> RacingEnv:
    from hydra import compose, initialize_config_dir

    from rl_env.factory import CONF_DIR, make_rl_env

    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return make_rl_env(compose("train", overrides=list(overrides)))


def test_pursuit_bases_recover_themselves_and_ftg_hands_over_to_the_raceline_controller():
    """FTG only reacts to the LiDAR: turned around, it drives the track the wrong way round and would
    never realign, so the recovery controller (PP) drives back for it; PP and MAP drive back themselves."""
    env = composed_env("controller=map")
    assert env.recovery.inner is env.base  # wrapped in the yaw-rate feedback (controllers.recovery)
    env = composed_env("controller=ftg")
    assert env.recovery.inner is not env.base and env.recovery.uses_raceline
    env.reset(seed=0)
    for _ in range(60):
        env.step(np.zeros(2))
    s = env._tick.s
    x, y, heading, _ = env.track.raceline.curve.at(s)
    assert recovery_time(env, env.car, (x, y, heading + 1.5), speed=3.0) < 10.0


def test_heading_filter_is_terminal_but_not_a_violation(c_track, turbo):
    env, car = make(c_track, turbo)
    env.reset()
    for _ in range(10):
        env.step(np.zeros(2))
    car.x[dyn.PSI] += 0.7  # beyond pi/6 relative heading, still inside the track
    psi0 = env.curricula.psi_filter
    _, r, term, _, info = env.step(np.zeros(2))
    assert term and r == -10.0 and info["heading_filter"] and not info["violation"]
    assert env.curricula.psi_filter == psi0


def test_curricula_widen_after_laps_and_clip(c_track, turbo):
    cfg = dataclasses.replace(RL, mode="e2e")
    env, car = make(c_track, turbo, cfg=cfg)
    env.reset()
    cur = env.curricula
    lo, hi = cfg.psi_filter

    class FakeLap:
        clean, violations, agent_violations, filter_stops, standing_start, time, max_speed = True, 0, 0, 0, False, 10.0, 5.0

    class FakeTick:
        lap = FakeLap()
        state = car.truth()

    for k in range(1, 7):
        env._on_lap(FakeTick())
        assert cur.psi_filter == pytest.approx(min(lo + 0.05 * k, hi))
    assert cur.alpha == pytest.approx(2.0)  # +0.5 after every three consecutive clean laps
    FakeLap.clean, FakeLap.violations, FakeLap.agent_violations = False, 1, 1
    env._on_lap(FakeTick())
    FakeLap.clean, FakeLap.violations, FakeLap.agent_violations = True, 0, 0
    env._on_lap(FakeTick())
    env._on_lap(FakeTick())
    assert cur.alpha == pytest.approx(2.0)  # the streak restarted after the lap with a violation
    for _ in range(100):
        env._on_lap(FakeTick())
    assert cur.psi_filter == pytest.approx(hi) and cur.alpha == pytest.approx(7.0)


def test_curricula_persist_across_episodes(c_track, turbo):
    cur = Curricula(psi_filter=1.0, alpha=3.0)
    env, car = make(c_track, turbo, curricula=cur)
    env.reset()
    assert env.curricula is cur and env.curricula.psi_filter == 1.0


def test_15hz_deployment_rate(c_track, turbo):
    env, car = make(c_track, turbo, cfg=dataclasses.replace(RL, rl_rate_hz=15.0))
    env.reset()
    for _ in range(15):
        env.step(np.zeros(2))
    assert car.now() == pytest.approx(1.0, abs=1e-6)
    assert len(car.sent) == 40  # the base controller still ticks at 40 Hz


def test_residual_mode_needs_a_base_controller(c_track, turbo):
    car = SimCar(c_track, lidar=None)
    with pytest.raises(ValueError, match="residual mode needs a base controller"):
        RacingEnv(car, c_track, None, Constant(0, 1), RL)
    with pytest.raises(ValueError, match="unknown RL mode 'foo'"):
        RLConfig(**{**vars(RL), "mode": "foo"})


def test_torchrl_env_specs():
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf
    from torchrl.envs.utils import check_env_specs

    from collectors.env_factory import make_env
    from rl_env.factory import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("train"), resolve=True)
    check_env_specs(make_env(cfg=cfg))
    check_env_specs(make_env(cfg={**cfg, "controller": {"name": "none"}}))
    assert math.isclose(cfg["rl"]["psi_filter"][0], math.pi / 6)


def test_hopeless_recovery_puts_a_simulated_car_back_on_the_line(c_track, turbo):
    """A car that cannot be driven back (here: a stub base that drives straight) is placed back."""
    env, car = make(c_track, turbo, base=Constant(0.0, 2.0), cfg=dataclasses.replace(RL, max_recovery_time=2.0))
    env.reset()
    car.x[dyn.PSI] += 1.2  # heading filter terminal
    _, r, term, _, _ = env.step(np.zeros(2))
    assert term
    t0 = car.now()
    env.reset()
    assert car.now() - t0 == pytest.approx(2.0, abs=0.1)  # tried for max_recovery_time, time went on
    assert env._tick.inside and abs(env._tick.d) < 0.05 and abs(env._tick.dpsi) < 0.05


def test_a_recovery_that_leaves_the_track_is_logged(c_track, turbo, tmp_path):
    """A boundary violation while the recovery drives is a crash on a real car too: events.csv names it
    (it breaks E2E's streak like the agent's own, and is not an RL terminal)."""
    env, car = make(c_track, turbo, base=Constant(0.0, 2.0), cfg=dataclasses.replace(RL, max_recovery_time=4.0),
                    events=EventLog(tmp_path / "events.csv"))
    env.reset()
    car.x[dyn.PSI] += 1.2  # heading filter terminal, the car inside the track: the straight-driving stub leaves it
    assert env.step(np.zeros(2))[2]
    env.reset()
    with open(tmp_path / "events.csv", newline="") as f:
        kinds = [r["event"] for r in csv.DictReader(f)]
    assert kinds[0] == "filter" and "recovery_violation" in kinds and "violation" not in kinds
    assert env.monitor.laps._violations >= 1 and env.monitor.laps._agent_violations == 0


class UnplaceableCar(Car):
    """A simulated car behind the bare ``Car`` port: like a real car, nobody can carry it back."""

    can_teleport = False  # the port's default, declared: no seed/reset/place

    def __init__(self, sim: SimCar):
        self.sim = sim
        self.rear_axle_offset = sim.rear_axle_offset

    def now(self):
        return self.sim.now()

    def state(self):
        return self.sim.state()

    def scan(self):
        return self.sim.scan()

    def send(self, steer, speed):
        self.sim.send(steer, speed)

    def advance_to(self, t):
        self.sim.advance_to(t)


def test_hopeless_recovery_stops_a_real_car_with_an_error(c_track, turbo):
    sim = RecordingCar(c_track, VEH, turbo, SimEffects.none(), lidar=None)
    sim.sent = []
    base = Constant(0.0, 2.0)
    env = RacingEnv(UnplaceableCar(sim), c_track, base, base, dataclasses.replace(RL, max_recovery_time=2.0))
    env.reset()
    sim.x[dyn.PSI] += 1.2
    assert env.step(np.zeros(2))[2]
    with pytest.raises(RuntimeError, match=r"did not realign the car within 2 s \(from d=.*dpsi=1\.\d+ rad.*the car was stopped"):
        env.reset()
    assert sim.sent[-1] == (0.0, 0.0)


def test_driving_budget_ends_a_recovery_and_truncates_the_next_step(c_track, turbo):
    """The battery is minutes of driving: a recovery that would go on past the budget stops at it,
    and the next step is truncated (the run stops there, not max_recovery_time later)."""
    env, car = make(c_track, turbo, base=Constant(0.0, 2.0), cfg=dataclasses.replace(RL, max_recovery_time=20.0), budget_s=3.0)
    env.reset()
    car.x[dyn.PSI] += 1.2  # heading filter terminal, and a base that never realigns
    _, _, term, trunc, _ = env.step(np.zeros(2))
    assert term and not trunc
    env.reset()
    assert 3.0 <= env.curricula.driven_s < 3.2
    _, _, _, trunc, _ = env.step(np.zeros(2))
    assert trunc
