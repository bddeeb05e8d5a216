"""A fixed synthetic replay batch shaped like MultiStepTransform output (tests and the loss benchmarks)."""
from __future__ import annotations

import torch
from tensordict import TensorDict

from losses.networks import ACTION, OBS


def random_batch(batch: int = 256, obs_dim: int = 129, act_dim: int = 2, seed: int = 0,
                 n_steps: int = 3, gamma: float = 0.96) -> TensorDict:
    """``batch`` random transitions with n-step fields (``steps_to_next_obs``, ``gamma``) and 10 % terminals."""
    g = torch.Generator().manual_seed(seed)
    steps = torch.randint(1, n_steps + 1, (batch, 1), generator=g)
    term = torch.rand(batch, 1, generator=g) < 0.1
    return TensorDict({
        OBS: torch.randn(batch, obs_dim, generator=g),
        ACTION: torch.rand(batch, act_dim, generator=g) * 2 - 1,
        "steps_to_next_obs": steps,
        "gamma": gamma ** steps.float(),
        "next": {OBS: torch.randn(batch, obs_dim, generator=g),
                 "reward": torch.randn(batch, 1, generator=g),
                 "terminated": term, "done": term.clone(),
                 "truncated": torch.zeros(batch, 1, dtype=torch.bool)},
    }, batch_size=[batch])
