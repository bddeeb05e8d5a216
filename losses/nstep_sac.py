"""n-step aware SAC on top of TorchRL's :class:`~torchrl.objectives.SACLoss`.

Two ways to evaluate the same loss, on the same parameters:

* ``loss(td)`` -- TorchRL's own ``SACLoss.forward`` (TensorDict in, TensorDict out). This is
  the reference: ``loss_function="l2"``, two Q-nets (stacked, evaluated with ``torch.vmap``
  inside TorchRL), automatic entropy tuning with ``target_entropy="auto"`` (= -2 for a 2-d
  action), TD(0) value estimator built with ``make_value_estimator(ValueEstimators.TD0,
  gamma=0.96)``.
* ``loss.fast_loss(obs, action, reward, next_obs, terminated, steps)`` -- the identical maths
  written directly on the tensors of ``loss.actor_network_params`` /
  ``loss.qvalue_network_params`` / ``loss.target_qvalue_network_params`` / ``loss.log_alpha``
  (the two Q-nets as one stacked ``baddbmm`` per layer, no TensorDict, no vmap, no
  distribution objects). Same random-number consumption as the reference, so on a fixed
  batch and seed both give the same numbers (checked in tests/test_async_plumbing.py).
  ``SoftUpdate(loss, tau)``, ``loss.state_dict()`` and the optimizers work unchanged.

n-step: TorchRL's ``TD0Estimator.value_estimate`` already reads ``steps_to_next_obs`` from the
batch (written by ``MultiStepTransform``) and bootstraps with ``gamma ** steps_to_next_obs``
(torchrl/objectives/value/advantages.py, ``TD0Estimator.value_estimate``), masked by
``("next", "terminated")``. No subclassing of the estimator is needed; the fast path does the
same (``gamma ** steps``). The ``"gamma"`` entry MultiStepTransform writes (= its own
gamma ** k) is *not* read by TorchRL, so the transform's gamma and the loss's gamma must
agree: :func:`check_gamma_consistency` asserts it on a batch.

:class:`SACUpdater` bundles loss + one optimizer + soft update for the hot loop and selects a
speed option (``mode``); ``benchmarks/train.py --loss-options`` measures them side by side.
"""
from __future__ import annotations

import contextlib
import functools
import math
import time
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators, group_optimizers

OBS = "observation"
ACTION = "action"


# ----------------------------------------------------------------------------------------------
# networks
# ----------------------------------------------------------------------------------------------
def make_action_spec(act_dim: int = 2) -> Bounded:
    return Bounded(low=-1.0, high=1.0, shape=(act_dim,), dtype=torch.float32)


def make_actor(obs_dim: int = 129, act_dim: int = 2, hidden: tuple[int, ...] = (256, 256)):
    """ProbabilisticActor: MLP (ReLU) -> NormalParamExtractor -> TanhNormal on [-1, 1]."""
    net = nn.Sequential(
        MLP(in_features=obs_dim, out_features=2 * act_dim, num_cells=list(hidden),
            activation_class=nn.ReLU),
        NormalParamExtractor(),
    )
    module = TensorDictModule(net, in_keys=[OBS], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=make_action_spec(act_dim),
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=False,
    )


def make_qnet(obs_dim: int = 129, act_dim: int = 2, hidden: tuple[int, ...] = (256, 256)):
    """Q(s, a): MLP over cat(observation, action) (torchrl's MLP concatenates its inputs)."""
    return ValueOperator(
        MLP(in_features=obs_dim + act_dim, out_features=1, num_cells=list(hidden),
            activation_class=nn.ReLU),
        in_keys=[OBS, ACTION],
    )


def make_actor_critic(obs_dim: int = 129, act_dim: int = 2, hidden=(256, 256)):
    return make_actor(obs_dim, act_dim, hidden), make_qnet(obs_dim, act_dim, hidden)


# ----------------------------------------------------------------------------------------------
# loss
# ----------------------------------------------------------------------------------------------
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


class NStepSACLoss(SACLoss):
    """SACLoss(l2, 2 Q-nets, auto alpha, target_entropy auto) + TD0(gamma) + a fast tensor path."""

    def __init__(self, actor, qnet, *, gamma: float = 0.96, alpha_init: float = 1.0,
                 action_spec=None, **kwargs):
        super().__init__(
            actor, qnet,
            num_qvalue_nets=2,
            loss_function="l2",
            alpha_init=alpha_init,
            fixed_alpha=False,
            target_entropy="auto",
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
        x = obs
        n = len(layers)
        for i, (w, b) in enumerate(layers):
            if i == n - 1:
                x = x.to(w.dtype)
            x = F.linear(x, w, b)
            if i < n - 1:
                x = x.relu_()
        loc, s = x.float().chunk(2, -1)
        scale = (F.softplus(s + self._sp_bias) + self._sp_min).clamp_min(self._scale_lb)
        eps = torch.empty_like(loc).normal_()  # same RNG use as torch.distributions.Normal.rsample
        pre = loc + eps * scale
        act = torch.tanh(pre).clamp(-self._tanh_lim, self._tanh_lim)
        # Normal log-prob of the pre-tanh value minus log|d tanh/dx| (TanhTransform's formula)
        logp = (-(eps * eps) * 0.5 - scale.log() - _HALF_LOG_2PI
                - 2.0 * (_LOG2 - pre - F.softplus(-2.0 * pre))).sum(-1)
        return act, logp

    @staticmethod
    def _q(layers, xt):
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
            h = h.relu_()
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


def check_gamma_consistency(loss: NStepSACLoss, batch: TensorDict, atol: float = 1e-5) -> None:
    """Assert that MultiStepTransform's stored ``gamma`` (= its gamma ** k) equals the loss's
    gamma ** steps_to_next_obs: TorchRL's TD0 reads only ``steps_to_next_obs``."""
    if "gamma" not in batch.keys() or "steps_to_next_obs" not in batch.keys():
        return
    want = loss.nstep_gamma ** batch["steps_to_next_obs"].double()
    got = batch["gamma"].double()
    if not torch.allclose(got.reshape(want.shape), want, atol=atol):
        raise ValueError("MultiStepTransform gamma != loss gamma (TD0 uses gamma ** steps_to_next_obs)")


# ----------------------------------------------------------------------------------------------
# batch -> tensors
# ----------------------------------------------------------------------------------------------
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


# ----------------------------------------------------------------------------------------------
# updater: loss + optimizer + soft update, with speed options
# ----------------------------------------------------------------------------------------------
MODES = (
    "torchrl",            # SACLoss.forward, 3 Adam (actor / critic / alpha), SoftUpdate
    "torchrl_grouped",    # SACLoss.forward, group_optimizers(...) -> one Adam step (foreach)
    "torchrl_bf16",       # torchrl_grouped under CPU bf16 autocast
    "torchrl_compile",    # torchrl_grouped with torch.compile(loss)
    "fast",               # fast_loss (fp32), one fused Adam, foreach soft update
    "fast_autocast",      # fast under CPU bf16 autocast
    "fast_bf16",          # fast with explicit bf16 matmuls (AMX), fp32 master weights/optimizer
    "fast_compile",       # fast with torch.compile(fast_loss)
    "fast_bf16_compile",  # fast_bf16 with torch.compile(fast_loss)
)


@dataclass
class UpdateMetrics:
    loss_actor: float
    loss_qvalue: float
    loss_alpha: float
    alpha: float
    entropy: float


class SACUpdater:
    """One SAC update per :meth:`step`: loss, one backward, optimizer step(s), soft update."""

    def __init__(self, loss: NStepSACLoss, *, lr: float = 3e-3, tau: float = 0.005,
                 mode: str = "fast_bf16"):
        if mode not in MODES:
            raise ValueError(f"mode {mode!r} not in {MODES}")
        self.loss = loss
        self.mode = mode
        self.target_updater = SoftUpdate(loss, tau=tau)
        self.tau = tau
        actor_p = list(loss.actor_network_params.values(True, True))
        critic_p = list(loss.qvalue_network_params.values(True, True))
        alpha_p = [loss.log_alpha]
        self.fused_optimizer = mode.startswith("fast")
        if mode == "torchrl":
            self.optimizers = [torch.optim.Adam(actor_p, lr=lr), torch.optim.Adam(critic_p, lr=lr),
                               torch.optim.Adam(alpha_p, lr=lr)]
        elif mode.startswith("torchrl"):
            self.optimizers = [group_optimizers(torch.optim.Adam(actor_p, lr=lr),
                                                torch.optim.Adam(critic_p, lr=lr),
                                                torch.optim.Adam(alpha_p, lr=lr))]
        else:
            # one Adam over every trainable tensor; fused=True is the single-kernel CPU path
            self.optimizers = [torch.optim.Adam(actor_p + critic_p + alpha_p, lr=lr, fused=True)]
        self._params = actor_p + critic_p + alpha_p
        keys = list(loss.qvalue_network_params.keys(True, True))
        self._src = [loss.qvalue_network_params.get(k) for k in keys]
        self._tgt = [loss.target_qvalue_network_params.get(k) for k in keys]
        self.autocast = mode in ("torchrl_bf16", "fast_autocast")
        self.compile_s = 0.0
        if mode.startswith("fast"):
            dtype = torch.bfloat16 if "bf16" in mode else None
            self._fn = functools.partial(loss.fast_loss, compute_dtype=dtype)
        else:
            self._fn = loss
        if "compile" in mode:
            self._fn = torch.compile(self._fn, dynamic=False)
            self._needs_warm = True
        else:
            self._needs_warm = False

    def _autocast(self):
        if self.autocast:
            return torch.autocast("cpu", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def step(self, batch) -> tuple[torch.Tensor, ...] | TensorDict:
        """``batch``: a TensorDict (torchrl modes) or the tuple from :func:`batch_tensors`."""
        t0 = time.perf_counter() if self._needs_warm else 0.0
        for opt in self.optimizers:
            opt.zero_grad(set_to_none=True)
        with self._autocast():
            if self.mode.startswith("fast"):
                if isinstance(batch, TensorDict):
                    batch = batch_tensors(batch)
                out = self._fn(*batch)
                total = out[0]
            else:
                td = batch if isinstance(batch, TensorDict) else _tensors_to_td(*batch)
                out = self._fn(td)
                total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
        total.backward()
        for opt in self.optimizers:
            opt.step()
        with torch.no_grad():
            if self.mode.startswith("fast"):
                torch._foreach_lerp_(self._tgt, self._src, self.tau)
            else:
                self.target_updater.step()
        if self._needs_warm:
            self.compile_s = time.perf_counter() - t0
            self._needs_warm = False
        return out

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


def _tensors_to_td(obs, action, reward, next_obs, terminated, steps):
    b = obs.shape[0]
    terminated = terminated.reshape(b, 1).bool()
    return TensorDict({
        OBS: obs, ACTION: action, "steps_to_next_obs": steps.reshape(b, 1),
        "next": {OBS: next_obs, "reward": reward.reshape(b, 1), "terminated": terminated,
                 "done": terminated.clone()},
    }, batch_size=[b])


def random_batch(batch: int = 256, obs_dim: int = 129, act_dim: int = 2, seed: int = 0,
                 n_steps: int = 3, gamma: float = 0.96) -> TensorDict:
    """A fixed synthetic replay batch shaped like MultiStepTransform output (for tests/benches)."""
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
