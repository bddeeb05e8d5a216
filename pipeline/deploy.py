"""Deployment of a learned policy through the paper's protocol: deterministic actions at 15 Hz,
the state machine recovering after violations, until 20 clean flying laps (or the cap)."""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from envs.rl_env import RacingEnv
from pipeline.driving import Trace
from pipeline.metrics import deployment_metrics, protocol_done


def deterministic_policy(actor: torch.nn.Module) -> Callable[[np.ndarray], np.ndarray]:
    """obs -> action with the actor's mode (tanh of the Gaussian mean), no exploration noise."""

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = actor(TensorDict({"observation": torch.as_tensor(obs, dtype=torch.float32)}, []))
        return td["action"].numpy()

    return act


def deploy_policy(env: RacingEnv, act: Callable[[np.ndarray], np.ndarray], clean_laps: int = 20, max_laps: int = 60,
                  max_time: float = 3600.0) -> tuple[Trace, dict]:
    """Drive ``env`` with ``act`` until the protocol is done; returns the per-tick trace and the metrics."""
    env.trace = []
    obs, _ = env.reset()
    t_end = env.car.now() + max_time
    try:
        while env.car.now() < t_end and not protocol_done(env.monitor.laps.laps, clean_laps, max_laps):
            obs, _, terminated, truncated, _ = env.step(act(obs))
            if terminated or truncated:
                obs, _ = env.reset()
    finally:
        env.car.stop()
    trace = Trace(laps=list(env.monitor.laps.laps), rows=env.trace)
    return trace, deployment_metrics(trace.laps, clean_laps)
