"""One SAC update: loss, one backward, optimizer step(s), soft update of the target critics.

Two modes, ``sac.update`` in ``conf/train.yaml``:

* ``fast_bf16`` (the default): :class:`~losses.sac_grads.SACGrads`, the hand-written forward and backward
  with its hidden-layer matmuls in bf16 (fp32 master weights and optimizer) where the CPU multiplies bf16
  natively (:func:`native_bf16`), in fp32 where it does not (said once in the log), compiled by ``torch.compile``
  when ``sac.compile`` is true; one fused Adam over every trainable tensor (``torch.optim.Adam(fused=True)``,
  its kernel called on cached state lists: :meth:`SACUpdater._adam_step`), a foreach lerp for the soft update;
* ``torchrl``: ``SACLoss.forward`` and autograd, one Adam per network, TorchRL's ``SoftUpdate``.

Both optimise the same loss (tests/test_losses.py); the speed options that were measured and not kept are
in ``benchmarks/loss_options.py``.
"""
from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import torch
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from losses.config import UPDATE_MODES as MODES
from losses.sac import FastSACLoss, batch_tensors
from losses.sac_grads import SACGrads

log = logging.getLogger("losses.updater")


@functools.cache
def native_bf16() -> bool:
    """Whether this CPU multiplies bf16 matrices in hardware (AVX-512 BF16 or AMX). Without, oneDNN emulates
    them: on an AVX2-only EPYC 1.1 GFLOP/s against 39.5 in fp32 at the update's layer shape, and the update ran
    at 3.4 updates/s instead of 66.6 (BENCHMARKS.md). Said once per process when it does not."""
    native = bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
    if not native:
        log.warning("this CPU has no bf16 matrix instructions (AVX-512 BF16, AMX): sac.update=fast_bf16 "
                    "computes its matmuls in fp32 (emulated bf16 matmuls are ~35x slower)")
    return native


def fast_dtype() -> torch.dtype | None:
    """The hidden-layer matmul dtype of ``fast_bf16`` on this machine: bf16, or None (fp32)."""
    return torch.bfloat16 if native_bf16() else None


@dataclass
class UpdateMetrics:
    loss_actor: float
    loss_qvalue: float
    loss_alpha: float
    alpha: float
    entropy: float


class SACUpdater:
    """One SAC update per :meth:`step`."""

    def __init__(self, loss: FastSACLoss, *, lr: float, tau: float, mode: str = "fast_bf16", compile: bool = False):
        if mode not in MODES:
            raise ValueError(f"sac.update={mode!r}: use one of {', '.join(MODES)}")
        self.loss, self.mode, self.tau = loss, mode, tau
        self.grads = SACGrads(loss, fast_dtype(), compile=compile) if mode == "fast_bf16" else None
        self.target_updater = SoftUpdate(loss, tau=tau)
        actor_p = list(loss.actor_network_params.values(True, True))
        critic_p = list(loss.qvalue_network_params.values(True, True))
        alpha_p = [loss.log_alpha]
        if mode == "torchrl":
            self.optimizers = [torch.optim.Adam(actor_p, lr=lr), torch.optim.Adam(critic_p, lr=lr),
                               torch.optim.Adam(alpha_p, lr=lr)]
        else:
            # one Adam over every trainable tensor; fused=True is the single-kernel CPU path
            self.optimizers = [torch.optim.Adam(actor_p + critic_p + alpha_p, lr=lr, fused=True)]
        # (params, exp_avgs, exp_avg_sqs, steps) of the fused Adam once its state exists; () = use Optimizer.step
        self._adam_lists = None
        self._policy_p = actor_p + alpha_p  # what a critic-only update leaves as it is
        self._was_critic_only = False
        keys = list(loss.qvalue_network_params.keys(True, True))
        self._src = [loss.qvalue_network_params.get(k) for k in keys]
        self._tgt = [loss.target_qvalue_network_params.get(k) for k in keys]

    def step(self, batch, critic_only: bool = False) -> tuple[torch.Tensor, ...] | TensorDict:
        """``batch``: a TensorDict (``torchrl``) or the tuple of :func:`~losses.sac.batch_tensors` (``fast_bf16``).
        ``critic_only``: update the critics (and their targets) only; the actor and the entropy coefficient stay
        as they are (``sac.critic_warmup_updates``). The first full update after critic-only ones starts the
        actor's and the coefficient's Adam moments afresh, as for a new optimizer."""
        if self._was_critic_only and not critic_only:
            self._restart_policy_moments()
        self._was_critic_only = critic_only
        if self.mode == "torchrl":
            for opt in self.optimizers:
                opt.zero_grad(set_to_none=True)
            out = self.loss(batch)
            (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
            for opt in self.optimizers[1:2] if critic_only else self.optimizers:  # [actor, critic, alpha]
                opt.step()
            with torch.no_grad():
                self.target_updater.step()
            return out
        # SACGrads writes every trainable tensor's .grad: nothing to zero
        out = self.grads(*(batch_tensors(batch) if isinstance(batch, TensorDict) else batch))
        if critic_only:  # with zero gradients (and zero moments, no weight decay) Adam leaves them unchanged
            torch._foreach_zero_([p.grad for p in self._policy_p])
        self._adam_step()
        with torch.no_grad():
            torch._foreach_lerp_(self._tgt, self._src, self.tau)
        return out

    @torch.no_grad()
    def _adam_step(self) -> None:
        """``Adam(fused=True).step()`` with its per-call Python taken out: the same kernel (``torch._fused_adam_``)
        on the optimizer's own state tensors, listed once. ``Optimizer.step`` regroups and re-reads 13 tensors'
        state on every call, ~0.2 ms of the ~4 ms update here (BENCHMARKS.md); torch has no lighter public entry.
        The first call (and the first after :meth:`load_state_dict`) is ``Optimizer.step`` itself, which creates the state;
        an optimizer this shortcut was not written for (several groups, AMSGrad, AdamW, a missing gradient) keeps
        ``Optimizer.step``."""
        opt = self.optimizers[0]
        if not self._adam_lists:  # None: no state yet; (): not the plain case
            opt.step()
            if self._adam_lists is None:
                group = opt.param_groups[0]
                params = list(group["params"])
                plain = (len(opt.param_groups) == 1 and not group["amsgrad"] and not group["differentiable"]
                         and not group.get("decoupled_weight_decay", False) and all(p.grad is not None for p in params))
                self._adam_lists = ((params, *([opt.state[p][k] for p in params] for k in ("exp_avg", "exp_avg_sq", "step")))
                                    if plain else ())
            return
        params, exp_avgs, exp_avg_sqs, steps = self._adam_lists
        group = opt.param_groups[0]
        torch._foreach_add_(steps, 1)
        torch._fused_adam_(params, [p.grad for p in params], exp_avgs, exp_avg_sqs, [], steps, lr=group["lr"],
                           beta1=group["betas"][0], beta2=group["betas"][1], weight_decay=group["weight_decay"],
                           eps=group["eps"], amsgrad=group["amsgrad"], maximize=group["maximize"])

    @torch.no_grad()
    def _restart_policy_moments(self) -> None:
        """Zero the Adam state (moments and step count) of the actor and the entropy coefficient."""
        for opt in self.optimizers:
            for p in self._policy_p:
                for v in opt.state.get(p, {}).values():
                    v.zero_()

    def warm_up(self, batch_size: int, obs_dim: int, act_dim: int) -> None:
        """Build the compiled update now, on a batch of zeros, leaving the parameters, the optimizer and the
        random-number stream as they were (the trainer calls it while the buffer fills)."""
        if self.grads is None or not self.grads.compiled:
            return
        zeros = torch.zeros(batch_size, obs_dim)
        batch = (zeros, torch.zeros(batch_size, act_dim), torch.zeros(batch_size), zeros.clone(),
                 torch.zeros(batch_size, dtype=torch.bool), torch.ones(batch_size, dtype=torch.int64))
        with torch.random.fork_rng(devices=[]):
            self.grads(*batch)
        self.optimizers[0].zero_grad(set_to_none=True)

    @staticmethod
    def metrics(out) -> UpdateMetrics:
        if isinstance(out, TensorDict):
            return UpdateMetrics(*(float(out[k]) for k in
                                   ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")))
        return UpdateMetrics(*(float(x) for x in out[1:]))

    def state_dict(self):
        return {"optimizers": [o.state_dict() for o in self.optimizers], "mode": self.mode}

    def load_state_dict(self, sd):
        for o, s in zip(self.optimizers, sd["optimizers"]):
            o.load_state_dict(s)
        self._adam_lists = None  # load_state_dict replaced the state tensors
