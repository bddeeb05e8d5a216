"""SAC's update gradients written out by hand: the loss of TorchRL's ``SACLoss`` and its exact backward, no autograd.

At this network size (obs 129, 2 x 256, batch 256) a bf16 matmul on this CPU's AMX units takes ~50-100 us, while
autograd's graph, its casts and its accumulation of gradients cost as much again around every one of them, and
``torch.compile`` of an autograd loss keeps most of that (BENCHMARKS.md, "where the time goes"). Neither torch
nor TorchRL has a faster SAC update for that regime, so the backward is written here once, by hand:

* the actor runs once over ``[next_obs; obs]`` (the target's next action and the actor loss's action in one pass);
* the online Q-nets run on ``(obs, action)`` (the critic loss) and on ``(obs, a_new)`` (the actor loss): their
  first layer's observation part is one matmul shared by both, its A action columns an fp32 multiply-add in
  the activation's loop; the backward takes the weight gradients from the critic half only (SACLoss detaches
  the Q-nets for the actor loss) and the action gradient from the actor half only;
* hidden-layer matmuls in bf16 (fp32 master weights, cast once per update; fp32 biases, added in the activation's
  loop; fp32 output layers, so that Q-values and the policy's loc/scale are not rounded to bf16), activations
  kept for the backward, each activation's derivative torch's own ``aten.*_backward`` op;
* with ``compile=True`` the whole forward + backward (a pure function of tensors) is one ``torch.compile``
  graph (inductor's C++ backend, ``cpp_wrapper``): its elementwise work fuses into a few loops. What made those
  loops fast here (BENCHMARKS.md): no concatenated inputs and no slices of a tensor that two losses share (each
  became a masked or gathering loop), the policy head and the actions feature-major ([A, B]: contiguous rows),
  an fp32 bias on a bf16 matmul (inductor fuses a bias of the matmul's dtype into oneDNN's slower addmm), the
  1-wide Q output layer as a reduction.

The two Q-nets are stacked ([2, out, in] weights, as TorchRL's vmap keeps them) and computed feature-major
([2, features, batch]) so that each weight enters its matmul untransposed. Same random-number use as
``SACLoss.forward`` (the next action's noise first, then the actor's), so on a fixed batch and seed both give the
same losses and, in fp32, the same gradients (tests/test_losses.py, for every activation).
"""
from __future__ import annotations

import math
from typing import Callable

import torch
import torch.nn.functional as F

from losses.sac import FastSACLoss

Tensor = torch.Tensor
aten = torch.ops.aten
_LOG2 = math.log(2.0)
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)

# name -> (forward that may overwrite its input, backward(grad, pre-activation, post-activation)); the
# same defaults as the torch.nn modules the networks are built of (losses/networks.py)
_ACTIVATIONS: dict[str, tuple[Callable[[Tensor], Tensor], Callable[[Tensor, Tensor, Tensor], Tensor]]] = {
    "relu": (torch.relu_, lambda g, x, y: aten.threshold_backward(g, y, 0)),
    "leaky_relu": (lambda x: F.leaky_relu(x, inplace=True),
                   lambda g, x, y: aten.leaky_relu_backward(g, y, 0.01, True)),
    "elu": (lambda x: F.elu(x, inplace=True), lambda g, x, y: aten.elu_backward(g, 1.0, 1, 1, True, y)),
    "tanh": (torch.tanh_, lambda g, x, y: aten.tanh_backward(g, y)),
    "silu": (F.silu, lambda g, x, y: aten.silu_backward(g, x)),
    "gelu": (F.gelu, lambda g, x, y: aten.gelu_backward(g, x)),
}
_NEEDS_INPUT = ("silu", "gelu")  # their derivative needs the activation's input, the others its output


class SACGrads:
    """One call per update: SACLoss's losses on a batch, with the gradient of their sum written into every
    trainable tensor's ``.grad`` (actor, online Q-nets, ``log_alpha``); the optimizer step is the caller's
    (:class:`~losses.updater.SACUpdater`).

    ``compute_dtype``: the hidden layers' matmul dtype (bf16, or None for fp32 throughout);
    ``compile``: run the forward + backward as one ``torch.compile`` graph (needs a C++ compiler).
    """

    def __init__(self, loss: FastSACLoss, compute_dtype: torch.dtype | None = torch.bfloat16, compile: bool = False):
        if loss.activation not in _ACTIVATIONS:
            raise ValueError(f"sac.activation={loss.activation!r}: the hand-written SAC backward has "
                             f"{', '.join(_ACTIVATIONS)}")
        self.loss, self.dtype, self.compiled = loss, compute_dtype, compile
        self._fwd, self._bwd = _ACTIVATIONS[loss.activation]
        self._keep_pre = loss.activation in _NEEDS_INPUT
        # one graph per batch shape (dynamic=False); cpp_wrapper calls its kernels from C++ (measured +12 %)
        self._fn = (torch.compile(self._compute, dynamic=False, options={"cpp_wrapper": True}) if compile
                    else self._compute)
        self._built = not compile

    # -- the two networks ----------------------------------------------------------------------
    def _cast(self, layers):
        if self.dtype is None:
            return layers
        # biases stay fp32: the add of a bf16 matmul's output and an fp32 bias runs in fp32 in the activation's
        # loop, where inductor would otherwise fuse a bf16 bias into oneDNN's addmm (measured 20-30 % slower here)
        return [(w.to(self.dtype), b) for w, b in layers[:-1]] + [layers[-1]]

    def _act(self, z: Tensor) -> tuple[Tensor | None, Tensor]:
        """(pre-activation if its derivative needs it, activation), both in the compute dtype."""
        dt = self.dtype or z.dtype
        pre = z.to(dt) if self._keep_pre else None
        return pre, self._fwd(z).to(dt)

    def _actor_forward(self, layers, x: Tensor):
        """MLP [N, in] -> [2A, N] fp32 (hidden layers row-major, the policy head's output feature-major, so that
        each of its rows is contiguous); returns (out, [(pre, post) per hidden layer], last input)."""
        acts = []
        for w, b in layers[:-1]:
            pre, x = self._act(torch.mm(x, w.t()) + b)
            acts.append((pre, x))
        w, b = layers[-1]
        x_last = x.to(w.dtype)
        return torch.mm(w, x_last.t()) + b.unsqueeze(1), acts, x_last

    def _cast_q(self, layers, obs_dim: int):
        """The Q-nets' layers for :meth:`_q_forward`: the first split into its observation columns (compute
        dtype) and its action columns (fp32), then as :meth:`_cast`."""
        (w, b), *rest = layers
        return [(w[..., :obs_dim].to(self.dtype or w.dtype), w[..., obs_dim:], b)] + self._cast(rest)

    def _q_forward(self, layers, x_obs: Tensor, actions: list[Tensor]):
        """Feature-major stacked Q-nets on (x_obs, a) for each ``a`` in ``actions`` ([N, O] and [A, N] -> q [E, N]
        fp32), plus what the backward needs: [(pre, post) of each hidden layer, each [E, out, N]]. The first
        layer's observation part is one matmul shared by every action; its A action columns are an fp32 sum that
        fuses into the activation's loop (no concatenated input, no K = O + A matmul)."""
        (w_o, w_a, b), *rest = layers
        e, out, obs_dim = w_o.shape
        z_obs = torch.mm(w_o.reshape(e * out, obs_dim), x_obs.t()).view(e, out, -1)
        res = []
        for a in actions:
            z = z_obs + b.unsqueeze(-1)
            for j in range(a.shape[0]):  # the action's few components, one multiply-add each
                z = z + w_a[..., j:j + 1] * a[j]
            acts = []
            for w, bb in rest:
                pre, h = self._act(z)
                acts.append((pre, h))
                if w.shape[1] == 1:  # the fp32 output layer as a reduction: the cast of h fuses into it
                    z = (h.to(w.dtype) * w.transpose(1, 2)).sum(1, keepdim=True) + bb.unsqueeze(-1)
                else:
                    z = torch.bmm(w, h) + bb.unsqueeze(-1)
            res.append((z.squeeze(1), acts))
        return res

    # -- one update's loss and gradients ---------------------------------------------------------
    @torch.no_grad()
    def __call__(self, obs, action, reward, next_obs, terminated, steps):
        """obs [B, O], action [B, A], reward [B] or [B, 1], next_obs [B, O], terminated [B] bool, steps [B]
        (steps_to_next_obs; ones for 1-step data) -> (total, loss_actor, loss_qvalue, loss_alpha, alpha,
        entropy), each a 0-d tensor; the gradients of ``total`` are in the parameters' ``.grad``."""
        ls = self.loss
        actor_m, q_m, qt_m = ls.linear_layers()
        n = obs.shape[0]
        # drawn outside the graph, in eager torch's order: the next action's noise, then the actor's
        eps = torch.empty(2 * n, action.shape[-1])
        eps[:n].normal_()
        eps[n:].normal_()
        # one canonical layout, so that every batch meets the same compiled graph; the action [A, B]
        batch = [x.reshape(n, -1).contiguous() for x in (obs, next_obs)]
        rest = [x.reshape(n).contiguous() for x in (reward, terminated, steps)]
        action_t = action.reshape(n, -1).t().contiguous()
        args = (actor_m, q_m, qt_m, ls.log_alpha, eps.t(), batch[0], action_t, rest[0], batch[1], rest[1], rest[2])
        try:
            outs, q_grads, actor_grads, d_log_alpha = self._fn(*args)
        except Exception as e:
            if self._built:
                raise
            # the first call compiles: a missing or failing compiler says what to do, not inductor's traceback
            first = (str(e).strip().splitlines() or [""])[0][:200]
            raise RuntimeError(f"sac.compile=true: torch.compile could not build the SAC update "
                               f"({type(e).__name__}: {first}); set sac.compile=false to run it uncompiled") from e
        self._built = True
        for (w_m, b_m), (dw, db) in zip(reversed(q_m), q_grads):
            w_m.grad, b_m.grad = dw, db
        for (w_m, b_m), (dw, db) in zip(reversed(actor_m), actor_grads):
            w_m.grad, b_m.grad = dw, db
        ls.log_alpha.grad = d_log_alpha.reshape(ls.log_alpha.shape)
        return outs

    def _compute(self, actor_m, q_m, qt_m, log_alpha, eps, obs, action, reward, next_obs, terminated, steps):
        """The losses and the gradients as a pure function of tensors (what ``torch.compile`` traces); ``eps``
        and ``action`` feature-major ([A, B]: the policy head works on contiguous rows of B)."""
        ls = self.loss
        obs_dim = obs.shape[1]
        actor_c, q_c, qt_c = self._cast(actor_m), self._cast_q(q_m, obs_dim), self._cast_q(qt_m, obs_dim)
        dt = self.dtype or obs.dtype
        n = obs.shape[0]
        alpha = log_alpha.exp()

        # actor over [next_obs; obs]: input rows (policy-head columns) :n for the critic target, n: for the actor loss
        x_actor = torch.cat([next_obs, obs]).to(dt)
        x_next, x_obs = x_actor[:n], x_actor[n:]
        out, actor_acts, actor_last_in = self._actor_forward(actor_c, x_actor)
        loc, s = out.chunk(2, 0)  # [A, 2n] each
        sp_in = s + ls.scale_bias
        scale_raw = F.softplus(sp_in) + ls.scale_min
        scale = scale_raw.clamp_min(ls.scale_lb)
        pre = loc + eps * scale
        t = torch.tanh(pre)
        act = t.clamp(-ls.tanh_lim, ls.tanh_lim)
        logp = (-(eps * eps) * 0.5 - scale.log() - _HALF_LOG_2PI
                - 2.0 * (_LOG2 - pre - F.softplus(-2.0 * pre))).sum(0)

        # critic target (target Q-nets, the next action)
        q_next = self._q_forward(qt_c, x_next, [act[:, :n]])[0][0]
        v_next = (q_next - alpha * logp[:n]).min(0)[0]
        target = reward + torch.pow(ls.nstep_gamma, steps.to(v_next.dtype)) * (~terminated).to(v_next.dtype) * v_next

        # online Q-nets on (obs, action) for the critic loss and on (obs, a_new) for the actor loss
        (q, acts_c), (q_new, acts_a) = self._q_forward(q_c, x_obs, [action, act[:, n:]])
        diff = q - target
        loss_q = diff.pow(2).sum(0).mean()
        q_min, q_arg = q_new.min(0)
        logp_new = logp[n:]
        loss_actor = (alpha * logp_new - q_min).mean()
        loss_alpha = (-log_alpha * (logp_new + ls.target_entropy)).mean()

        # backward through the Q-nets: the critic loss's dL/dq gives the weight gradients, the actor loss's
        # (-1/n at the smaller of the Q-values) only the gradient of the action
        n_q = q.shape[0]
        g_c = (diff * (2.0 / n)).unsqueeze(1)  # [E, 1, n]
        g_a = ((torch.arange(n_q).unsqueeze(1) == q_arg).to(q.dtype) * (-1.0 / n)).unsqueeze(1)
        q_grads = []
        for i in range(len(q_c) - 1, 0, -1):  # layer i's input is hidden activation i - 1
            w = q_c[i][0]
            h_in = acts_c[i - 1][1]
            if w.shape[1] == 1:  # the fp32 output layer: a reduction and an outer product, elementwise
                dw = (g_c * h_in.to(w.dtype)).sum(-1, keepdim=True).transpose(1, 2)
                up_c, up_a = w.transpose(1, 2) * g_c, w.transpose(1, 2) * g_a
            else:
                dw = torch.bmm(g_c, h_in.transpose(1, 2))
                up_c, up_a = torch.bmm(w.transpose(1, 2), g_c), torch.bmm(w.transpose(1, 2), g_a)
            q_grads.append((dw, g_c.sum(-1, dtype=torch.float32)))
            g_c = self._bwd(up_c.to(dt), *acts_c[i - 1])
            g_a = self._bwd(up_a.to(dt), *acts_a[i - 1])
        w1_o, w1_a, _ = q_c[0]
        e, hid, _ = w1_o.shape
        g_c, g_a = g_c.reshape(e * hid, n), g_a.reshape(e * hid, n)
        dw1 = torch.cat([torch.mm(g_c, x_obs), torch.mm(g_c, action.t().to(dt))], 1).view(e, hid, -1)
        q_grads.append((dw1, g_c.sum(-1, dtype=torch.float32).view(e, hid)))
        d_act = torch.mm(w1_a.reshape(e * hid, -1).t().to(dt), g_a).float()  # [A, n], summed over the nets

        # backward through the squashed Gaussian to the actor's output (columns n: only)
        t_n, eps_n, scale_n = t[:, n:], eps[:, n:], scale[:, n:]
        inside = (t_n >= -ls.tanh_lim) & (t_n <= ls.tanh_lim)
        a_over_n = alpha / n
        # d logp / d pre of the tanh correction -2(log 2 - x - softplus(-2x)) is 2 tanh(x)
        d_pre = d_act * inside * (1.0 - t_n * t_n) + a_over_n * 2.0 * t_n
        d_scale = d_pre * eps_n - a_over_n / scale_n
        d_s = d_scale * (scale_raw[:, n:] >= ls.scale_lb) * torch.sigmoid(sp_in[:, n:])
        g = torch.cat([d_pre, d_s], 0)  # [2A, n] fp32
        actor_grads = []
        w_last = actor_c[-1][0]
        actor_grads.append((g.mm(actor_last_in[n:]), g.sum(1)))
        g = g.t().mm(w_last)
        for i in range(len(actor_c) - 2, -1, -1):
            pre_h, post_h = actor_acts[i]
            if g.dtype != dt:
                g = g.to(dt)
            g = self._bwd(g, None if pre_h is None else pre_h[n:], post_h[n:])
            x_in = actor_acts[i - 1][1][n:] if i > 0 else x_obs
            actor_grads.append((g.t().mm(x_in), g.sum(0, dtype=torch.float32)))
            if i > 0:
                g = g.mm(actor_c[i][0])

        total = loss_actor + loss_q + loss_alpha
        outs = (total, loss_actor, loss_q, loss_alpha, alpha, -logp_new.mean())
        q_grads = [(dw.float(), db.float()) for dw, db in q_grads]
        actor_grads = [(dw.float(), db.float()) for dw, db in actor_grads]
        return outs, q_grads, actor_grads, -(logp_new + ls.target_entropy).mean()

