"""The gymnasium ids of the pipeline's RL env (``rl_env.registration``): gymnasium's checks, the same
env as the pipeline builds, Stable-Baselines3's SAC on it, one-line errors."""
from __future__ import annotations

import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rl_env  # noqa: F401  (registers the ids)
from rl_env.env import RacingEnv
from rl_env.factory import default_config, make_rl_env


@pytest.mark.parametrize("env_id, size", [("f1tenth/Residual-v0", 129), ("f1tenth/E2E-v0", 127)])
def test_registered_envs_pass_gymnasiums_checks(env_id, size):
    env = gym.make(env_id)
    try:
        assert isinstance(env.unwrapped, RacingEnv)
        assert env.observation_space.shape == (size,)
        check_env(env.unwrapped, skip_render_check=True)
        obs, _ = env.reset(seed=0)
        assert obs.shape == (size,)
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert obs.shape == (size,) and np.isfinite(reward)
    finally:
        env.close()


def test_arguments_reach_the_config():
    env = gym.make("f1tenth/Residual-v0", tires="tpu", overrides=["rl.penalty=5", "env.effects.actuation_delay=0.04"])
    try:
        u = env.unwrapped
        assert u.cfg.penalty == 5.0 and u.car.tires.name == "tpu" and u.car.delay_steps == 8  # 0.04 s at 200 Hz
        assert type(u.base).__name__ == "MAPController"  # conf/train.yaml's controller
    finally:
        env.close()


def test_naming_the_module_needs_no_import():
    code = ("import gymnasium as gym; env = gym.make('rl_env:f1tenth/E2E-v0'); "
            "print(env.observation_space.shape); env.close()")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(127,)"


def test_close_stops_the_car():
    env = gym.make("f1tenth/Residual-v0")
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.ones(2, np.float32))
    sent = []
    car = env.unwrapped.car
    car.send = lambda steer, speed: sent.append((steer, speed))
    env.close()
    assert sent == [(0.0, 0.0)]


def test_the_registered_env_is_the_pipelines():
    env = gym.make("f1tenth/Residual-v0", controller="pp", track="y_track", seed=3)
    ref = make_rl_env(default_config(["controller=pp", "track=y_track"]), seed=3)
    try:
        assert type(env.unwrapped.base).__name__ == type(ref.base).__name__ == "PurePursuit"
        assert env.unwrapped.track.name == ref.track.name == "y_track"
        assert env.unwrapped.cfg == ref.cfg
        obs, _ = env.reset(seed=3)
        ref_obs, _ = ref.reset(seed=3)
        np.testing.assert_array_equal(obs, ref_obs)
        action = np.array([0.3, -0.2], np.float32)
        np.testing.assert_array_equal(env.step(action)[0], ref.step(action)[0])
    finally:
        env.close()
        ref.car.stop()


@pytest.mark.parametrize("kwargs, match", [
    (dict(track="nowhere"), r"unknown track 'nowhere'; choose from c_track, custom, generated, y_track"),
    (dict(tires="slicks"), r"unknown tires 'slicks'; choose from tpu, turbo"),
    (dict(controller="mpc"), r"unknown residual base controller 'mpc'; choose from ftg, map, pp"),
    (dict(overrides=["track=nowhere"]), r"Could not find 'track/nowhere'.*Available options in 'track': c_track custom generated y_track$"),
    (dict(overrides=["controller=none"]), r"RL mode 'e2e'; use f1tenth/E2E-v0"),
])
def test_bad_options_fail_with_one_line_naming_them(kwargs, match):
    with pytest.raises(ValueError, match=match) as e:
        gym.make("f1tenth/Residual-v0", **kwargs)
    assert "\n" not in str(e.value) and str(e.value).startswith("f1tenth/Residual-v0: ")
    with pytest.raises(ValueError, match=r"^f1tenth/E2E-v0: unknown track 'nowhere'; choose from c_track, custom, generated, y_track$"):
        gym.make("f1tenth/E2E-v0", track="nowhere")


@pytest.mark.slow
def test_stable_baselines3_sac_trains_on_the_residual_env():
    sb3 = pytest.importorskip("stable_baselines3", reason="Stable-Baselines3 is not installed (pip install stable-baselines3)")
    t0 = time.monotonic()
    env = gym.make("f1tenth/Residual-v0")
    try:
        model = sb3.SAC("MlpPolicy", env, learning_starts=100, batch_size=64, seed=0, device="cpu")
        model.learn(300)
        obs, _ = env.reset(seed=0)
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(action)
    finally:
        env.close()
    print(f"SB3 SAC, 300 steps: {time.monotonic() - t0:.1f} s")
