"""The SAC update's speed options that were measured and not kept (``python -m benchmarks.train --loss-options``).

Production (``losses/updater.py``, ``sac.update``) has two modes: ``fast_bf16`` and ``torchrl``. This module
adds, for the benchmark only, the other ways of running the *same* loss (``FastSACLoss.forward`` or
``FastSACLoss.fast_loss``: no copy of the maths here, only how it is called, optimised and compiled):

* ``torchrl_grouped``: ``SACLoss.forward``, the three Adams merged by ``group_optimizers`` (one step);
* ``torchrl_bf16``: ``torchrl_grouped`` under CPU bf16 autocast;
* ``torchrl_compile``: ``torchrl_grouped`` with ``torch.compile(loss)``;
* ``fast``: ``fast_loss`` in fp32, one fused Adam, foreach soft update (= ``fast_bf16`` without bf16);
* ``fast_autocast``: ``fast`` under CPU bf16 autocast;
* ``fast_compile`` / ``fast_bf16_compile``: ``fast`` / ``fast_bf16`` with ``torch.compile(fast_loss)``.

:func:`make_updater` gives the production :class:`~losses.updater.SACUpdater` itself for its two modes, so the
benchmark measures them exactly as the trainer runs them.
"""
from __future__ import annotations

import contextlib
import functools

import torch
from tensordict import TensorDict
from torchrl.objectives import group_optimizers

from losses.sac import FastSACLoss, batch_tensors
from losses.updater import MODES as PRODUCTION_MODES
from losses.updater import SACUpdater

OPTION_MODES = ("torchrl_grouped", "torchrl_bf16", "torchrl_compile",
                "fast", "fast_autocast", "fast_compile", "fast_bf16_compile")
# the order of the benchmark's table: each TorchRL variant, then each fused one
ALL_MODES = ("torchrl", "torchrl_grouped", "torchrl_bf16", "torchrl_compile",
             "fast", "fast_autocast", "fast_bf16", "fast_compile", "fast_bf16_compile")


def is_fast(mode: str) -> bool:
    """Whether ``mode`` runs the fused ``fast_loss`` (batch: the tensors of ``batch_tensors``) or
    ``SACLoss.forward`` (batch: a TensorDict)."""
    return mode.startswith("fast")


def compute_dtype(mode: str):
    """The dtype of the fused loss's hidden-layer matmuls in ``mode`` (None: fp32)."""
    return torch.bfloat16 if "bf16" in mode and is_fast(mode) else None


class OptionUpdater(SACUpdater):
    """:class:`SACUpdater` with one of :data:`OPTION_MODES`: built as the production mode it varies
    (``fast_bf16`` for the fused ones, ``torchrl`` for the others: same optimizers, same soft update),
    then the option applied to how the loss is called."""

    def __init__(self, loss: FastSACLoss, *, lr: float, tau: float, mode: str):
        if mode not in OPTION_MODES:
            raise ValueError(f"mode {mode!r}: one of {', '.join(OPTION_MODES)} "
                             f"(production modes: SACUpdater, {', '.join(PRODUCTION_MODES)})")
        super().__init__(loss, lr=lr, tau=tau, mode="fast_bf16" if is_fast(mode) else "torchrl")
        self.mode = mode
        if not is_fast(mode):
            self.optimizers = [group_optimizers(*self.optimizers)]
        self.autocast = mode in ("torchrl_bf16", "fast_autocast")
        self._fn = functools.partial(loss.fast_loss, compute_dtype=compute_dtype(mode)) if is_fast(mode) else loss
        if "compile" in mode:  # compiles on the first call (the benchmark's first_step_s)
            self._fn = torch.compile(self._fn, dynamic=False)

    def _autocast(self):
        return torch.autocast("cpu", dtype=torch.bfloat16) if self.autocast else contextlib.nullcontext()

    def forward(self, batch):
        """The loss outputs of this mode on ``batch``, without an update."""
        with self._autocast():
            if is_fast(self.mode):
                return self._fn(*(batch_tensors(batch) if isinstance(batch, TensorDict) else batch))
            return self._fn(batch)

    def step(self, batch):
        for opt in self.optimizers:
            opt.zero_grad(set_to_none=True)
        out = self.forward(batch)
        total = out[0] if is_fast(self.mode) else out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
        total.backward()
        for opt in self.optimizers:
            opt.step()
        with torch.no_grad():
            if is_fast(self.mode):
                torch._foreach_lerp_(self._tgt, self._src, self.tau)
            else:
                self.target_updater.step()
        return out


def make_updater(loss: FastSACLoss, *, lr: float, tau: float, mode: str) -> SACUpdater:
    """The production updater for ``fast_bf16`` / ``torchrl``, an :class:`OptionUpdater` for the others."""
    if mode in PRODUCTION_MODES:
        return SACUpdater(loss, lr=lr, tau=tau, mode=mode)
    if mode in OPTION_MODES:
        return OptionUpdater(loss, lr=lr, tau=tau, mode=mode)
    raise ValueError(f"mode {mode!r}: one of {', '.join(ALL_MODES)}")


def loss_outputs(updater: SACUpdater, batch: TensorDict):
    """The loss outputs of ``updater``'s mode on ``batch`` (a TensorDict), without an update: what its
    :meth:`step` differentiates (production modes: as ``SACUpdater.step`` calls the loss)."""
    if isinstance(updater, OptionUpdater):
        return updater.forward(batch)
    if updater.mode == "torchrl":
        return updater.loss(batch)
    return updater.loss.fast_loss(*batch_tensors(batch), compute_dtype=torch.bfloat16)
