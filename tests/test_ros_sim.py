"""The ROS path end to end against the simulator bridge (``envs.ros.sim_node``) over real DDS: the
40 Hz round trip, the RL env over ROS against the simulator's on the same states, a paused simulator."""
from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from benchmarks.ros_roundtrip import measure, start_sim_node, stop_sim_node
from rl_env.factory import CONF_DIR, make_rl_env
from tests.rosutil import DriveRecorder, ros, wait_until  # noqa: F401  (the ros fixture)

DOMAIN = 31

pytestmark = pytest.mark.slow  # starts training or ROS processes



@pytest.mark.alone  # 40 Hz on the wall clock
def test_round_trip_at_40_hz_without_loss(ros):  # noqa: F811
    """Reliable subscriptions with room for a lagging test process (on a shared 2-core machine), so any
    missing message is a transport loss, not the keep-last-5 sensor QoS dropping old samples."""
    deep = {"reliability": "reliable", "depth": 100}
    r = measure(seconds=5.0, domain_id=DOMAIN, qos={"odom": deep, "scan": deep})
    assert r["odom"]["missing"] == r["scan"]["missing"] == 0, r
    assert r["odom"]["received"] >= 245 and r["scan"]["received"] >= 195, r
    assert r["drive"]["sent"] >= 195 and r["drive"]["received_by_sim"] == r["drive"]["total_sent"], r
    for topic in ("odom", "scan", "drive"):  # well inside the 25 ms control period (p99: whatever the load)
        assert r[topic]["median_ms"] < 10.0 and r[topic]["p99_ms"] < 250.0, r


def ros_config(domain_id: int, *overrides: str) -> dict:
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("ros_run", overrides=[f"env.ros.domain_id={domain_id}", "env.ros.wait_for_data_s=60",
                                            *overrides])
    return OmegaConf.to_container(cfg, resolve=True)


@pytest.fixture(scope="module")
def ros_env(ros):  # noqa: F811
    sim = start_sim_node(domain_id=DOMAIN + 1)
    recorder = DriveRecorder(DOMAIN + 1)
    cfg = ros_config(DOMAIN + 1, "controller=pp", "env.ros.stale_odom_s=0.3")  # tolerant of a loaded machine
    try:
        env = make_rl_env(cfg, seed=0)
    except BaseException:
        recorder.close()
        print(stop_sim_node(sim)[-3000:])
        raise
    yield cfg, env, sim, recorder
    env.car.close()
    recorder.close()
    stop_sim_node(sim)


def test_observation_and_reward_equal_the_simulators_on_the_same_state(ros_env):
    from envs.monitor import RaceMonitor
    from envs.sim import dynamics as dyn

    cfg, env, _, _ = ros_env
    env.reset()
    rng = np.random.default_rng(0)
    steps = []
    for _ in range(15):
        before = env._tick
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-0.3, 0.3, 2).astype(np.float32))
        assert not truncated, info
        steps.append((before, env._tick, env._base_cmd, env._residual, obs, reward, terminated))
    assert steps[-1][1].state.v_x > 0.5, "the simulated car did not drive: commands did not arrive"
    assert sum(s[5] for s in steps) > 0.0

    ideal = {k: 0.0 for k in ("actuation_delay", "noise_pos", "noise_yaw", "noise_v_x", "noise_v_y", "noise_yaw_rate")}
    sim_env = make_rl_env({**cfg, "env": {**cfg["env"], "name": "sim", "effects": ideal, "lidar": None}}, seed=0)
    L = sim_env.track.length

    def tick_at(st):  # the simulated car put in the state the ROS car received
        sim_env.car.place((st.x, st.y, st.yaw), speed=st.v_x)
        sim_env.car.x[dyn.VY], sim_env.car.x[dyn.R] = st.v_y, st.yaw_rate
        return RaceMonitor(sim_env.car, sim_env.track).update()

    for before, after, base_cmd, residual, obs, reward, terminated in steps:
        sim_env._base_cmd, sim_env._residual = base_cmd, residual
        t0, t1 = tick_at(before.state), tick_at(after.state)
        np.testing.assert_allclose(sim_env.observation(t1), obs, rtol=0, atol=1e-6)
        progress = (t1.s - t0.s + 0.5 * L) % L - 0.5 * L
        expected = -sim_env.cfg.penalty if terminated else sim_env.cfg.progress_gain * progress
        assert reward == pytest.approx(expected, abs=1e-6)


def test_paused_simulator_stops_the_car_and_truncates_the_episode(ros_env):
    _, env, sim, recorder = ros_env
    env.reset()
    zero = np.zeros(2, np.float32)
    env.step(zero)
    paused_at = []

    def pause():
        paused_at.append(time.monotonic())
        os.kill(sim.pid, signal.SIGSTOP)

    threading.Timer(0.03, pause).start()
    try:
        for _ in range(10):  # RL steps of 100 ms go on until the odometry is older than the limit
            _, _, terminated, truncated, info = env.step(zero)
            if truncated:
                break
        assert truncated and not terminated and info["car_fault"]
        t_stop = wait_until(lambda: recorder.first_stop_after(paused_at[0]), 2.0, "a stop after the pause")
        late = t_stop - paused_at[0]
        assert late < env.car.cfg.stale_odom_s + 0.08, f"stop {1e3 * late:.0f} ms after the simulator paused"
        time.sleep(0.2)
        assert all((s, v) == (0.0, 0.0) for _, s, v in recorder.since(t_stop))
    finally:
        os.kill(sim.pid, signal.SIGCONT)
    env.reset()  # waits for fresh odometry
    _, _, _, truncated, info = env.step(zero)
    assert not truncated and not info["car_fault"]


def test_use_sim_time_follows_the_simulators_clock(ros):  # noqa: F811
    """With ``use_sim_time`` the car's time is the simulator's /clock: here twice the wall clock."""
    from envs.ros.car import RosCar
    from envs.ros.config import RosConfig

    domain = DOMAIN + 2
    sim = start_sim_node("clock=true", "rate=2", domain_id=domain)
    try:
        # the clock is under test, not the staleness limit: at rate=2 the default 100 ms of /clock is
        # only 50 ms of wall time, which a busy 2-core machine's scheduling can exceed
        car = RosCar(RosConfig(domain_id=domain, use_sim_time=True, wait_for_data_s=60.0, stale_odom_s=0.5))
        try:
            wall0, t0 = time.monotonic(), car.now()
            for k in range(1, 41):  # one second of simulated driving at 40 Hz
                car.send(0.0, 1.0)
                car.advance_to(t0 + 0.025 * k)
                assert abs(car.state().t - car.now()) < 0.3  # odometry at 50 Hz of /clock, plus scheduling
            wall = time.monotonic() - wall0
            assert 0.35 < wall < 1.0, f"1 s of /clock took {wall:.2f} s of wall time"
        finally:
            car.close()
    finally:
        stop_sim_node(sim)
