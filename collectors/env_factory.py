"""The acting side's environment: the racing env of a run's config, wrapped for TorchRL.

Module-level so that it pickles into the collector's worker process (spawn start method).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import torch
from torchrl.envs import GymWrapper

from pipeline.factory import make_rl_env


def make_env(cfg: Mapping[str, Any], seed: int = 0, events: str | Path | None = None, gate=None, curricula=None):
    """TorchRL env (GymWrapper over ``envs.rl_env.RacingEnv``) for a plain-dict train config."""
    torch.set_num_threads(1)
    env = make_rl_env(cfg, seed=seed, events=Path(events) if events else None, gate=gate, curricula=curricula)
    return GymWrapper(env, device="cpu")
