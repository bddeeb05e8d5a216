"""SAC's loss: TorchRL's :class:`~torchrl.objectives.SACLoss`, configured as the paper's, with raw-tensor views
of its parameters for the hand-written update.

``loss(td)`` is TorchRL's own ``SACLoss.forward`` (TensorDict in, TensorDict out) and the reference of the
production update: ``loss_function="l2"``, two Q-nets (stacked, evaluated with ``torch.vmap`` inside
TorchRL), automatic entropy tuning towards ``sac.target_entropy`` ("auto" = -2 for a 2-d action), TD(0)
value estimator built with ``make_value_estimator(ValueEstimators.TD0, gamma)``.
:class:`losses.sac_grads.SACGrads` computes the same loss and its gradients on the tensors of
``loss.actor_network_params`` / ``loss.qvalue_network_params`` / ``loss.target_qvalue_network_params`` /
``loss.log_alpha`` (:meth:`FastSACLoss.linear_layers`), so ``SoftUpdate(loss, tau)``, ``loss.state_dict()``
and the optimizers work unchanged.

n-step: TorchRL's ``TD0Estimator.value_estimate`` already reads ``steps_to_next_obs`` from the
batch (written by ``MultiStepTransform``) and bootstraps with ``gamma ** steps_to_next_obs``,
masked by ``("next", "terminated")``: no subclass of the estimator is needed; ``SACGrads`` does
the same. The ``"gamma"`` entry MultiStepTransform writes (= its own gamma ** k) is *not* read
by TorchRL, so the transform's gamma and the loss's gamma must agree:
:func:`check_gamma_consistency` asserts it on a batch.
"""
from __future__ import annotations

import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor
from torch import nn
from torchrl.objectives import SACLoss, ValueEstimators

from losses.networks import ACTION, OBS, activation_class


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


class FastSACLoss(SACLoss):
    """SACLoss(l2, 2 Q-nets, learned alpha) + TD0(gamma), and what the hand-written update reads of it:
    its Linear layers as (weight, bias) tensors and the constants of its TanhNormal policy head."""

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
        # the policy head's constants: NormalParamExtractor's biased softplus scale, the TanhNormal's clamp
        npe = [m for m in actor.modules() if isinstance(m, NormalParamExtractor)][0]
        self.scale_bias = float(npe.scale_mapping.bias)
        self.scale_min = float(npe.scale_mapping.min_val)
        self.scale_lb = float(npe.scale_lb)
        self.tanh_lim = 1.0 - torch.finfo(torch.float32).resolution
        activation_class(activation)  # a clear error for an unknown name
        self.activation = activation

    # -- parameter views for the hand-written update ----------------------------------------------
    def refresh_param_cache(self):
        """Re-read the tensors (call after anything that replaces, not updates, parameters)."""
        self._fast_params = (
            _linear_params(self.actor_network, self.actor_network_params),
            _linear_params(self.qvalue_network, self.qvalue_network_params),
            _linear_params(self.qvalue_network, self.target_qvalue_network_params),
        )
        return self._fast_params

    def linear_layers(self):
        """([(W, b)] of the actor, of the stacked online Q-nets, of the stacked target Q-nets): the
        parameter tensors themselves (Q's W is [2, out, in]), so an update of them is seen here."""
        return self._fast_params if self._fast_params is not None else self.refresh_param_cache()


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
