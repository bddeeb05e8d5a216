"""SAC's loss: TorchRL's :class:`~torchrl.objectives.SACLoss`, and the same maths fused on raw tensors.

Two ways to evaluate the same loss, on the same parameters:

* ``loss(td)`` -- TorchRL's own ``SACLoss.forward`` (TensorDict in, TensorDict out). This is
  the reference: ``loss_function="l2"``, two Q-nets (stacked, evaluated with ``torch.vmap``
  inside TorchRL), automatic entropy tuning towards ``sac.target_entropy`` ("auto" = -2 for a
  2-d action), TD(0) value estimator built with ``make_value_estimator(ValueEstimators.TD0, gamma)``.
* ``loss.fast_loss(obs, action, reward, next_obs, terminated, steps)`` -- the identical maths
  written directly on the tensors of ``loss.actor_network_params`` /
  ``loss.qvalue_network_params`` / ``loss.target_qvalue_network_params`` / ``loss.log_alpha``
  (the two Q-nets as one stacked ``baddbmm`` per layer, no TensorDict, no vmap, no
  distribution objects). Same random-number consumption as the reference, so on a fixed
  batch and seed both give the same numbers (checked in tests/test_async_plumbing.py).
  Written by hand because TorchRL's loss spends most of an update in TensorDict and vmap
  overhead at this network size (BENCHMARKS.md); ``SoftUpdate(loss, tau)``,
  ``loss.state_dict()`` and the optimizers work unchanged.

n-step: TorchRL's ``TD0Estimator.value_estimate`` already reads ``steps_to_next_obs`` from the
batch (written by ``MultiStepTransform``) and bootstraps with ``gamma ** steps_to_next_obs``,
masked by ``("next", "terminated")``: no subclass of the estimator is needed; the fast path does
the same. The ``"gamma"`` entry MultiStepTransform writes (= its own gamma ** k) is *not* read
by TorchRL, so the transform's gamma and the loss's gamma must agree:
:func:`check_gamma_consistency` asserts it on a batch.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor
from torch import nn
from torchrl.objectives import SACLoss, ValueEstimators

from losses.networks import ACTION, OBS, activation_class

# in-place versions where torch has them (the hidden activations are never needed again)
_INPLACE_ACTIVATIONS = {"relu": torch.relu_, "elu": lambda x: F.elu(x, inplace=True),
                        "leaky_relu": lambda x: F.leaky_relu(x, inplace=True), "silu": lambda x: F.silu(x, inplace=True)}


def _linear_params(module: nn.Module, params: TensorDict) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """[(W, b), ...] of the Linear layers of ``module``, taken from the functional ``params``."""
    names = [n for n, _ in module.named_parameters()]
    out = []
    for name in names:
        if name.endswith(".weight"):
            w = params.get(tuple(name.split(".")))
            b = params.get(tuple(name[: -len("weight")].split(".")[:-1]) + ("bias",))
            out.append((w, b))
    return out


_LOG2 = math.log(2.0)
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


class FastSACLoss(SACLoss):
    """SACLoss(l2, 2 Q-nets, learned alpha) + TD0(gamma), and :meth:`fast_loss`, its fused copy."""

    def __init__(self, actor, qnet, *, gamma: float, alpha_init: float, target_entropy: float | str = "auto",
                 activation: str = "relu", action_spec=None, **kwargs):
        super().__init__(
            actor, qnet,
            num_qvalue_nets=2,
            loss_function="l2",
            alpha_init=alpha_init,
            fixed_alpha=False,
            target_entropy=target_entropy,
            delay_qvalue=True,
            action_spec=action_spec if action_spec is not None else actor.spec,
            **kwargs,
        )
        self.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        self.nstep_gamma = float(gamma)
        self._fast_params = None
        npe = [m for m in actor.modules() if isinstance(m, NormalParamExtractor)][0]
        self._sp_bias = float(npe.scale_mapping.bias)
        self._sp_min = float(npe.scale_mapping.min_val)
        self._scale_lb = float(npe.scale_lb)
        self._tanh_lim = 1.0 - torch.finfo(torch.float32).resolution
        activation_class(activation)  # a clear error for an unknown name
        self._act = _INPLACE_ACTIVATIONS.get(activation) or getattr(F, activation)

    # -- parameter views for the fast path -------------------------------------------------------
    def refresh_param_cache(self):
        """Re-read the tensors (call after anything that replaces, not updates, parameters)."""
        self._fast_params = (
            _linear_params(self.actor_network, self.actor_network_params),
            _linear_params(self.qvalue_network, self.qvalue_network_params),
            _linear_params(self.qvalue_network, self.target_qvalue_network_params),
        )
        return self._fast_params

    def _params(self):
        return self._fast_params if self._fast_params is not None else self.refresh_param_cache()

    # -- fast path ---------------------------------------------------------------------------------
    def _actor_sample(self, layers, obs):
        act_fn = self._act
        x = obs
        n = len(layers)
        for i, (w, b) in enumerate(layers):
            if i == n - 1:
                x = x.to(w.dtype)
            x = F.linear(x, w, b)
            if i < n - 1:
                x = act_fn(x)
        loc, s = x.float().chunk(2, -1)
        scale = (F.softplus(s + self._sp_bias) + self._sp_min).clamp_min(self._scale_lb)
        eps = torch.empty_like(loc).normal_()  # same RNG use as torch.distributions.Normal.rsample
        pre = loc + eps * scale
        act = torch.tanh(pre).clamp(-self._tanh_lim, self._tanh_lim)
        # Normal log-prob of the pre-tanh value minus log|d tanh/dx| (TanhTransform's formula)
        logp = (-(eps * eps) * 0.5 - scale.log() - _HALF_LOG_2PI
                - 2.0 * (_LOG2 - pre - F.softplus(-2.0 * pre))).sum(-1)
        return act, logp

    def _q(self, layers, xt):
        """xt: [in, B] (contiguous, feature-major input) -> [E, B] for the E stacked Q-nets.

        Activations are kept feature-major ([E, features, B]) so that every weight enters its
        matmul untransposed: the weight gradients then come out contiguous, which avoids a
        strided bf16->fp32 copy plus an AccumulateGrad copy per layer (~0.5 ms/update here).
        The first layer is one addmm for both nets ([E*out, in] @ [in, B]).
        """
        w, b = layers[0]
        e, out, inp = w.shape
        h = torch.addmm(b.reshape(e * out, 1), w.reshape(e * out, inp), xt).view(e, out, -1)
        n = len(layers)
        for i, (w, b) in enumerate(layers[1:], 1):
            h = self._act(h)
            if i == n - 1:
                h = h.to(w.dtype)
            h = torch.baddbmm(b.unsqueeze(-1), w, h)
        return h.squeeze(1).float()

    def fast_loss(self, obs, action, reward, next_obs, terminated, steps, compute_dtype=None):
        """Same value as ``SACLoss.forward`` on the corresponding TensorDict.

        obs [B, O], action [B, A], reward [B] or [B,1], next_obs [B, O], terminated [B] bool,
        steps [B] (steps_to_next_obs; pass ones for 1-step data). ``compute_dtype=torch.bfloat16``
        runs the matmuls in bf16 (each fp32 master tensor is cast once per call, gradients
        flow back to the fp32 masters); everything after the last layer is fp32.
        Returns (total_loss, loss_actor, loss_qvalue, loss_alpha, alpha, entropy).
        """
        actor_l, q_l, qt_l = self._params()
        if compute_dtype is not None:
            # hidden layers in compute_dtype; the (tiny) output layers stay fp32 so Q-values and
            # loc/scale are not rounded to bf16 (2^-8 relative: ~1 on a Q of 250).
            cast = lambda layers: [(w.to(compute_dtype), b.to(compute_dtype))  # noqa: E731
                                   for w, b in layers[:-1]] + [layers[-1]]
            actor_l, q_l, qt_l = cast(actor_l), cast(q_l), cast(qt_l)
            dt = compute_dtype
        else:
            dt = obs.dtype
        obs_c, next_obs_c, action_c = obs.to(dt), next_obs.to(dt), action.to(dt)
        reward = reward.reshape(-1)
        terminated = terminated.reshape(-1)
        steps = steps.reshape(-1)
        alpha = self.log_alpha.detach().exp()
        # critic target (reference order: next-action sample first)
        with torch.no_grad():
            a_next, logp_next = self._actor_sample(actor_l, next_obs_c)
            q_next = self._q(qt_l, torch.cat([next_obs_c.t(), a_next.to(dt).t()]))
            v_next = (q_next - alpha * logp_next).min(0)[0]
            disc = torch.pow(self.nstep_gamma, steps.to(v_next.dtype))
            target = reward + disc * (~terminated).to(v_next.dtype) * v_next
        obs_t = obs_c.t()
        q_pred = self._q(q_l, torch.cat([obs_t, action_c.t()]))
        loss_q = (q_pred - target).pow(2).sum(0).mean()
        # actor (Q params detached, like SACLoss._cached_detached_qvalue_params)
        a_new, logp = self._actor_sample(actor_l, obs_c)
        q_det = [(w.detach(), b.detach()) for w, b in q_l]
        q_new = self._q(q_det, torch.cat([obs_t, a_new.to(dt).t()])).min(0)[0]
        loss_actor = (alpha * logp - q_new).mean()
        logp_d = logp.detach()
        loss_alpha = (-self.log_alpha * (logp_d + self.target_entropy)).mean()
        total = loss_actor + loss_q + loss_alpha
        return total, loss_actor.detach(), loss_q.detach(), loss_alpha.detach(), alpha, -logp_d.mean()


def check_gamma_consistency(loss: FastSACLoss, batch: TensorDict, atol: float = 1e-5) -> None:
    """Assert that MultiStepTransform's stored ``gamma`` (= its gamma ** k) equals the loss's
    gamma ** steps_to_next_obs: TorchRL's TD0 reads only ``steps_to_next_obs``."""
    if "gamma" not in batch.keys() or "steps_to_next_obs" not in batch.keys():
        return
    want = loss.nstep_gamma ** batch["steps_to_next_obs"].double()
    got = batch["gamma"].double()
    if not torch.allclose(got.reshape(want.shape), want, atol=atol):
        raise ValueError("MultiStepTransform gamma != loss gamma (TD0 uses gamma ** steps_to_next_obs)")


def batch_tensors(td: TensorDict):
    """(obs, action, reward, next_obs, terminated, steps) from a sampled replay-buffer batch."""
    nxt = td.get("next")
    steps = td.get("steps_to_next_obs", None)
    obs = td.get(OBS)
    if steps is None:
        steps = torch.ones(obs.shape[0], dtype=torch.int64)
    term = nxt.get("terminated", None)
    if term is None:
        term = nxt.get("done")
    return (obs, td.get(ACTION), nxt.get("reward"), nxt.get(OBS), term, steps)
