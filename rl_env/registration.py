"""The pipeline's RL env as gymnasium ids, for gymnasium and Stable-Baselines3 users.

    import gymnasium as gym
    import rl_env  # registers the ids (or name the module: gym.make("rl_env:f1tenth/Residual-v0"))

    env = gym.make("f1tenth/Residual-v0", controller="map", track="c_track", tires="turbo",
                   overrides=["rl.penalty=5", "env.effects.actuation_delay=0.04"], seed=0)
    env = gym.make("f1tenth/E2E-v0", track="y_track")

Every argument is optional and defaults to the main job's configuration (``conf/train.yaml``);
``overrides`` are Hydra-style, as on the command line. The env is exactly the one the pipeline
trains on, ``rl_env.factory.make_rl_env(default_config(overrides), seed=seed)`` (a ``RacingEnv``,
``env.unwrapped``), under one thin wrapper: ``env.close()`` stops the car. It has no driving budget
and no time limit of its own (``gym.make(..., max_episode_steps=N)`` adds one).
"""
from __future__ import annotations

from typing import Sequence

import gymnasium as gym

from envs.car import CarFault
from rl_env.factory import E2E_CONTROLLER, config_options, default_config, make_rl_env, rl_config

RESIDUAL_ID = "f1tenth/Residual-v0"
E2E_ID = "f1tenth/E2E-v0"
NOT_A_RESIDUAL_BASE = (E2E_CONTROLLER, "mpc")  # no base at all (E2E), a reference controller only


class StopCarOnClose(gym.Wrapper):
    """``close()`` commands the car to a standstill (a real car stops; closing twice is harmless)."""

    def close(self) -> None:
        try:
            self.env.unwrapped.car.stop()
        except CarFault:
            pass  # a car in a fault has already stopped itself
        super().close()


def _choice(env_id: str, group: str, value: str | None, choices: Sequence[str], what: str | None = None) -> list[str]:
    if value is None:
        return []
    if value not in choices:
        raise ValueError(f"{env_id}: unknown {what or group} {value!r}; choose from {', '.join(choices)}")
    return [f"{group}={value}"]


def _config(env_id: str, named: list[str], overrides: Sequence[str]) -> dict:
    from hydra.errors import HydraException

    if isinstance(overrides, str):
        overrides = [overrides]
    try:
        return default_config([*named, *overrides])
    except HydraException as e:  # Hydra's messages span lines and end with its search path: one line
        text = str(e).split("Config search path")[0]
        raise ValueError(f"{env_id}: " + " ".join(line.strip() for line in text.splitlines() if line.strip())) from None


def _make(env_id: str, named: list[str], overrides: Sequence[str], seed: int | None, render_mode: str | None,
          mode: str) -> gym.Env:
    if render_mode is not None:
        raise ValueError(f"{env_id}: no render modes (got render_mode={render_mode!r})")
    cfg = _config(env_id, named, overrides)
    got = rl_config(cfg).mode
    if got != mode:
        raise ValueError(f"{env_id}: the overrides give RL mode {got!r}; use {E2E_ID if got == 'e2e' else RESIDUAL_ID}")
    return StopCarOnClose(make_rl_env(cfg, seed=int(cfg["seed"] if seed is None else seed)))


def make_residual_env(controller: str | None = None, track: str | None = None, tires: str | None = None,
                      overrides: Sequence[str] = (), seed: int | None = None,
                      render_mode: str | None = None) -> gym.Env:
    """``f1tenth/Residual-v0``: the residual policy on top of a base ``controller`` (pp, map, ftg)."""
    bases = [c for c in config_options("controller") if c not in NOT_A_RESIDUAL_BASE]
    named = (_choice(RESIDUAL_ID, "controller", controller, bases, "residual base controller")
             + _choice(RESIDUAL_ID, "track", track, config_options("track"))
             + _choice(RESIDUAL_ID, "tires", tires, config_options("tires")))
    return _make(RESIDUAL_ID, named, overrides, seed, render_mode, "residual")


def make_e2e_env(track: str | None = None, tires: str | None = None, overrides: Sequence[str] = (),
                 seed: int | None = None, render_mode: str | None = None) -> gym.Env:
    """``f1tenth/E2E-v0``: end to end (``controller=none``), the speed curriculum, PP recovering."""
    named = ([f"controller={E2E_CONTROLLER}"] + _choice(E2E_ID, "track", track, config_options("track"))
             + _choice(E2E_ID, "tires", tires, config_options("tires")))
    return _make(E2E_ID, named, overrides, seed, render_mode, "e2e")
