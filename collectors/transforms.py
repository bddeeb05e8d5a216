"""Replay-buffer write transforms of the acting side.

HDRA (Heuristic Delayed Reward Adjustment, the paper's Section 3): when a transition ends in a
terminal state with the penalty -p, the N - 1 transitions before it (in the same episode) get
their stored reward decreased by a linearly decaying term:

    r[k - j] -= (N - j) / N * p      for j = 1 ... N - 1,

where k is the terminal transition, which itself keeps exactly -p. (The paper's equation and its
pseudocode disagree on the indexing; this is the reading the project implements: the closest
predecessor loses (N - 1) / N * p, the (N - 1)-th loses p / N.)

TorchRL has no such transform, and a transform never sees the storage, so this one holds the
last N - 1 transitions back before they reach storage: nothing that was written (and possibly
sampled) changes afterwards. At a terminal (or any episode end) everything held is released.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform


class HDRA(Transform):
    """Write-side transform for data shaped [..., time]; holds back up to ``steps - 1`` transitions.

    Returns what can no longer change, or None while everything is held back.
    """

    def __init__(self, steps: int = 10, penalty: float = 10.0, reward_key=("next", "reward"),
                 terminal_key=("next", "terminated"), done_key=("next", "done")):
        super().__init__()
        if steps < 1:
            raise ValueError(f"HDRA steps must be >= 1, got {steps}")
        self.steps = steps
        self.penalty = float(penalty)
        self.reward_key, self.terminal_key, self.done_key = reward_key, terminal_key, done_key
        self._held: TensorDictBase | None = None

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        data = tensordict if self._held is None else torch.cat([self._held, tensordict], -1)
        T = data.batch_size[-1]
        reward = data.get(self.reward_key)
        r = reward.clone().reshape(-1, T)  # [envs, time]
        terminal = data.get(self.terminal_key).reshape(-1, T).bool()
        done = data.get(self.done_key).reshape(-1, T).bool()
        penalised = terminal & torch.isclose(r, torch.full_like(r, -self.penalty))
        for row, k in zip(*torch.nonzero(penalised, as_tuple=True)):
            for j in range(1, self.steps):
                i = int(k) - j
                if i < 0 or bool(done[row, i]):  # the start, or the previous episode ended there
                    break
                r[row, i] -= (self.steps - j) / self.steps * self.penalty
        data.set(self.reward_key, r.reshape(reward.shape))
        # Release, per env, everything up to its last episode end and all but its newest steps - 1
        # frames; with several envs the earliest of those points holds for all (time is shared).
        keep_from = T
        for row in done:
            ends = torch.nonzero(row, as_tuple=True)[0]
            keep_from = min(keep_from, max(T - (self.steps - 1), int(ends[-1]) + 1 if len(ends) else 0))
        self._held = data[..., keep_from:]
        return data[..., :keep_from] if keep_from else None

    def held(self) -> int:
        """Number of transitions currently held back."""
        return 0 if self._held is None else self._held.shape[-1]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict  # nothing to do when sampling
