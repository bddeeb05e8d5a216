"""The SAC update's speed options that are not the production default (``python -m benchmarks.train --loss-options``).

Production (``losses/updater.py``, ``sac.update``) has two modes: ``fast_bf16`` (the hand-written update of
``losses/sac_grads.py``, compiled when ``sac.compile`` is true, as conf/train.yaml has it) and ``torchrl``
(``SACLoss.forward`` + autograd). This module adds, for the benchmark only, other ways of running the *same*
loss (no copy of the maths here, only how it is called, optimised and compiled):

* ``torchrl_grouped``: ``SACLoss.forward``, the three Adams merged by ``group_optimizers`` (one step);
* ``torchrl_bf16``: ``torchrl_grouped`` under CPU bf16 autocast;
* ``torchrl_compile``: ``torchrl_grouped`` with ``torch.compile(loss)``;
* ``fast_bf16_eager``: ``fast_bf16`` without ``torch.compile`` (``sac.compile=false``);
* ``fast_fp32``: ``fast_bf16_eager`` with fp32 matmuls.

Options measured by earlier versions and removed with the autograd copy of the loss they ran on (an autograd
``fast_loss``: fp32, under autocast, compiled) are in BENCHMARKS.md. :func:`make_updater` gives the production
:class:`~losses.updater.SACUpdater` itself for its two modes, so the benchmark measures them as the trainer runs them.
"""
from __future__ import annotations

import contextlib

import torch
from tensordict import TensorDict
from torchrl.objectives import group_optimizers

from losses.sac import FastSACLoss, batch_tensors
from losses.sac_grads import SACGrads
from losses.updater import MODES as PRODUCTION_MODES
from losses.updater import SACUpdater

OPTION_MODES = ("torchrl_grouped", "torchrl_bf16", "torchrl_compile", "fast_bf16_eager", "fast_fp32")
# the order of the benchmark's table: each TorchRL variant, then each hand-written one
ALL_MODES = ("torchrl", "torchrl_grouped", "torchrl_bf16", "torchrl_compile", "fast_fp32", "fast_bf16_eager",
             "fast_bf16")


def is_fast(mode: str) -> bool:
    """Whether ``mode`` runs the hand-written update (batch: the tensors of ``batch_tensors``) or
    ``SACLoss.forward`` (batch: a TensorDict)."""
    return mode.startswith("fast")


class OptionUpdater(SACUpdater):
    """:class:`SACUpdater` with one of :data:`OPTION_MODES`: built as the production mode it varies
    (``fast_bf16`` for the hand-written ones, ``torchrl`` for the others: same optimizers, same soft update),
    then the option applied to how the loss is called."""

    def __init__(self, loss: FastSACLoss, *, lr: float, tau: float, mode: str):
        if mode not in OPTION_MODES:
            raise ValueError(f"mode {mode!r}: one of {', '.join(OPTION_MODES)} "
                             f"(production modes: SACUpdater, {', '.join(PRODUCTION_MODES)})")
        super().__init__(loss, lr=lr, tau=tau, mode="fast_bf16" if is_fast(mode) else "torchrl")
        if is_fast(mode):  # bf16 or fp32 as named, whatever the production mode picks on this CPU
            self.grads = SACGrads(loss, None if mode == "fast_fp32" else torch.bfloat16)
        else:
            self.optimizers = [group_optimizers(*self.optimizers)]
            self._fn = torch.compile(loss, dynamic=False) if mode == "torchrl_compile" else loss
        self.option = mode

    def _autocast(self):
        return (torch.autocast("cpu", dtype=torch.bfloat16) if self.option == "torchrl_bf16"
                else contextlib.nullcontext())

    def forward(self, batch: TensorDict):
        """The loss outputs of this mode on ``batch``, with the gradients of a fast mode in ``.grad``."""
        if is_fast(self.option):
            return self.grads(*batch_tensors(batch))
        with self._autocast():
            return self._fn(batch)

    def step(self, batch):
        if is_fast(self.option):
            return super().step(batch)
        for opt in self.optimizers:
            opt.zero_grad(set_to_none=True)
        out = self.forward(batch)
        (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
        for opt in self.optimizers:
            opt.step()
        with torch.no_grad():
            self.target_updater.step()
        return out


def make_updater(loss: FastSACLoss, *, lr: float, tau: float, mode: str, compile: bool) -> SACUpdater:
    """The production updater for ``fast_bf16`` (``compile``: ``sac.compile``) / ``torchrl``, an
    :class:`OptionUpdater` for the others."""
    if mode in PRODUCTION_MODES:
        return SACUpdater(loss, lr=lr, tau=tau, mode=mode, compile=compile)
    if mode in OPTION_MODES:
        return OptionUpdater(loss, lr=lr, tau=tau, mode=mode)
    raise ValueError(f"mode {mode!r}: one of {', '.join(ALL_MODES)}")


def loss_outputs(updater: SACUpdater, batch: TensorDict):
    """The loss outputs of ``updater``'s mode on ``batch`` (a TensorDict), without an optimizer step."""
    if isinstance(updater, OptionUpdater):
        return updater.forward(batch)
    if updater.mode == "torchrl":
        return updater.loss(batch)
    return updater.grads(*batch_tensors(batch))


# ----------------------------------------------------------------------------------------------
# the arithmetic limit of one update on this CPU
# ----------------------------------------------------------------------------------------------
def update_flops(obs_dim: int, act_dim: int, hidden: tuple[int, ...], batch: int, n_q: int = 2) -> int:
    """Multiply-add FLOPs (2 per MAC) of the matmuls of one hand-written update (``losses/sac_grads.py``):
    the actor forward on 2B rows, the target Q-nets on B, the online Q-nets on 2B (their first layer's
    observation part on B: shared by both halves), their weight gradients on B and data gradients (layers after
    the first) on 2B plus the action gradient, the actor's weight gradients on B and data gradients on B."""
    actor = [obs_dim, *hidden, 2 * act_dim]
    q = [obs_dim + act_dim, *hidden, 1]
    a_mac = sum(x * y for x, y in zip(actor, actor[1:]))
    q_mac = sum(x * y for x, y in zip(q, q[1:]))
    b = batch
    online = n_q * (b * obs_dim * q[1] + 2 * b * (q_mac - obs_dim * q[1]))
    macs = (2 * b * a_mac + n_q * b * q_mac + online                   # forward: actor, target Q, online Q
            + n_q * b * q_mac + n_q * 2 * b * (q_mac - q[0] * q[1])    # Q: weight grads, data grads
            + n_q * b * act_dim * q[1]                                 # Q: d(Q)/d(action)
            + b * a_mac + b * (a_mac - actor[0] * actor[1]))           # actor: weight grads, data grads
    return 2 * macs


def gemm_gflops(dtype: torch.dtype, m: int, k: int, n: int, reps: int = 50) -> float:
    """Median GFLOP/s of one [m, k] @ [k, n] matmul on one thread."""
    import statistics
    import time

    a, b = torch.randn(m, k, dtype=dtype), torch.randn(k, n, dtype=dtype)
    for _ in range(5):
        a @ b
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        a @ b
        ts.append(time.perf_counter() - t0)
    return 2 * m * k * n / statistics.median(ts) / 1e9


def arithmetic_reference(obs_dim: int, act_dim: int, hidden: tuple[int, ...], batch: int) -> dict:
    """FLOPs per update and the updates/s they allow at this CPU's measured matmul rates, fp32 and bf16: at the
    update's own layer shape ([2B, H] @ [H, H]) and at a large square matmul (the peak)."""
    flops = update_flops(obs_dim, act_dim, hidden, batch)
    h = max(hidden)
    out = {"gflop_per_update": flops / 1e9}
    for name, dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16)):
        for shape, (m, k, n) in (("layer", (2 * batch, h, h)), ("peak", (2048, 2048, 2048))):
            rate = gemm_gflops(dtype, m, k, n, reps=50 if shape == "layer" else 5)
            out[f"{name}_{shape}_gflops"] = rate
            out[f"{name}_{shape}_limit_updates_per_s"] = rate * 1e9 / flops
    return out
