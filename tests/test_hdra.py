"""HDRA and n-step replay-buffer write transforms with exact numbers."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs.transforms import MultiStepTransform

from collectors.buffer import WriteChain
from collectors.transforms import HDRA

P = 10.0


def traj(rewards, terminal_at=(), truncated_at=(), start=0):
    """A [T]-shaped batch of transitions; 'step' numbers them for bookkeeping."""
    T = len(rewards)
    term = torch.zeros(T, 1, dtype=torch.bool)
    trunc = torch.zeros(T, 1, dtype=torch.bool)
    for i in terminal_at:
        term[i] = True
    for i in truncated_at:
        trunc[i] = True
    step = torch.arange(start, start + T, dtype=torch.float32).unsqueeze(-1)
    return TensorDict({
        "observation": step, "step": step,
        "next": {"observation": step + 1, "reward": torch.tensor(rewards, dtype=torch.float32).unsqueeze(-1),
                 "terminated": term, "truncated": trunc, "done": term | trunc},
    }, batch_size=[T])


def write(transform, batches):
    out = []
    for b in batches:
        o = transform.inv(b)
        if o is not None and o.shape[-1]:
            out.append(o)
    return torch.cat(out, -1) if out else None


def test_penalty_spreads_linearly_over_the_previous_n_minus_1():
    h = HDRA(steps=10, penalty=P)
    rewards = [1.0] * 14 + [-P]
    out = write(h, [traj(rewards, terminal_at=[14])])
    r = out["next", "reward"].squeeze(-1)
    assert len(r) == 15 and h.held() == 0  # a terminal releases everything
    expected = [1.0] * 5 + [1.0 - (10 - j) / 10 * P for j in range(9, 0, -1)] + [-P]
    assert r.tolist() == pytest.approx(expected)
    assert r[13] == pytest.approx(1.0 - 9.0) and r[5] == pytest.approx(1.0 - 1.0)


def test_terminal_soon_after_start_or_after_previous_terminal():
    h = HDRA(steps=10, penalty=P)
    # terminal 3 steps after the start: only 3 predecessors exist
    out = write(h, [traj([2.0, 2.0, 2.0, -P], terminal_at=[3])])
    assert out["next", "reward"].squeeze(-1).tolist() == pytest.approx([2 - 7, 2 - 8, 2 - 9, -P])
    # next episode: terminal 2 steps after the previous one; the old episode is not touched again
    out = write(h, [traj([2.0, 2.0, -P], terminal_at=[2], start=4)])
    assert out["next", "reward"].squeeze(-1).tolist() == pytest.approx([2 - 8, 2 - 9, -P])
    # two terminals in one batch, 3 apart
    h2 = HDRA(steps=10, penalty=P)
    out = write(h2, [traj([1.0, -P, 1.0, 1.0, -P], terminal_at=[1, 4])])
    assert out["next", "reward"].squeeze(-1).tolist() == pytest.approx([1 - 9, -P, 1 - 8, 1 - 9, -P])


def test_terminal_across_write_boundaries_changes_earlier_batches():
    """Transitions written one at a time (the collector's 1-frame batches) are held back until final."""
    h = HDRA(steps=10, penalty=P)
    released = []
    for k in range(12):
        o = h.inv(traj([1.0], start=k))
        if o is not None:
            released += o["next", "reward"].squeeze(-1).tolist()
        assert h.held() <= 9
    assert released == [1.0, 1.0, 1.0]  # only what no terminal can reach anymore
    o = h.inv(traj([-P], terminal_at=[0], start=12))
    tail = o["next", "reward"].squeeze(-1).tolist()
    assert tail == pytest.approx([1 - (10 - j) / 10 * P for j in range(9, 0, -1)] + [-P])
    assert h.held() == 0


def test_truncation_and_positive_terminal_are_not_penalised():
    h = HDRA(steps=4, penalty=P)
    out = write(h, [traj([1.0, 1.0, 1.0], truncated_at=[2]), traj([1.0, 5.0], terminal_at=[1], start=3)])
    assert out["next", "reward"].squeeze(-1).tolist() == [1.0, 1.0, 1.0, 1.0, 5.0]


def test_nothing_in_storage_changes_after_it_was_written():
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=HDRA(steps=5, penalty=P))
    for k in range(8):
        rb.extend(traj([1.0], start=k))
    before = rb[:]["next", "reward"].clone()
    rb.extend(traj([-P], terminal_at=[0], start=8))
    after = rb[:]["next", "reward"]
    assert torch.equal(after[: len(before)], before)  # what was stored before stays as it was
    assert after.squeeze(-1).tolist() == pytest.approx([1.0] * 4 + [1 - P / 5, 1 - 2 * P / 5, 1 - 3 * P / 5, 1 - 4 * P / 5, -P])


def test_n_step_after_hdra_with_hand_computed_returns():
    """HDRA then 3-step returns (gamma 0.96), never across the episode end, gamma^k for the actual k."""
    g = 0.96
    rb = ReplayBuffer(storage=LazyTensorStorage(100),
                      transform=WriteChain(HDRA(steps=3, penalty=P), MultiStepTransform(n_steps=3, gamma=g, done_keys=["done"])))
    # episode: r = 1, 1, 1, 1, -P (terminal); HDRA(3): r3 -= 2/3 P, r2 -= 1/3 P
    rb.extend(traj([1.0, 1.0, 1.0, 1.0, -P], terminal_at=[4]))
    for k in range(5, 12):  # the next episode, one frame per write, pushes the tail through
        rb.extend(traj([2.0], start=k))
    data = rb[:]
    adj = [1.0, 1.0, 1.0 - P / 3, 1.0 - 2 * P / 3, -P]
    first = data[data["step"].squeeze(-1) < 5]
    returns = first["next", "reward"].squeeze(-1).tolist()
    expected = [adj[0] + g * adj[1] + g**2 * adj[2], adj[1] + g * adj[2] + g**2 * adj[3],
                adj[2] + g * adj[3] + g**2 * adj[4], adj[3] + g * adj[4], adj[4]]
    assert returns == pytest.approx(expected, abs=1e-5)
    k = first["steps_to_next_obs"].squeeze(-1).tolist()
    assert k == [3, 3, 3, 2, 1]
    assert first["gamma"].squeeze(-1).tolist() == pytest.approx([g**3, g**3, g**3, g**2, g])
    # bootstrap state: the n-th next observation, and windows reaching the terminal are done
    assert first["next", "observation"].squeeze(-1).tolist() == [3.0, 4.0, 5.0, 5.0, 5.0]
    # "terminated" (what the value target masks the bootstrap with) is shifted with the window,
    # so every window that reaches the terminal state does not bootstrap
    assert first["next", "terminated"].squeeze(-1).tolist() == [False, False, True, True, True]
