"""The actor and the critic of SAC as TorchRL modules: an MLP to a TanhNormal policy on [-1, 1]^A,
and Q(s, a) over the concatenated observation and action (two of them, stacked by ``SACLoss``)."""
from __future__ import annotations

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from losses.config import ACTIVATIONS as ACTIVATION_CLASSES

OBS = "observation"
ACTION = "action"

# the activations ``sac.activation`` may name; the fused update applies the same ones (losses/sac.py)
ACTIVATIONS: dict[str, type[nn.Module]] = {name: getattr(nn, cls) for name, cls in ACTIVATION_CLASSES.items()}


def activation_class(name: str) -> type[nn.Module]:
    if name not in ACTIVATIONS:
        raise ValueError(f"sac.activation={name!r}: use one of {', '.join(ACTIVATIONS)}")
    return ACTIVATIONS[name]


def make_action_spec(act_dim: int) -> Bounded:
    return Bounded(low=-1.0, high=1.0, shape=(act_dim,), dtype=torch.float32)


def make_actor(obs_dim: int, act_dim: int, hidden: tuple[int, ...], activation: str = "relu") -> ProbabilisticActor:
    """ProbabilisticActor: MLP -> NormalParamExtractor -> TanhNormal on [-1, 1]."""
    net = nn.Sequential(
        MLP(in_features=obs_dim, out_features=2 * act_dim, num_cells=list(hidden),
            activation_class=activation_class(activation)),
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


def make_qnet(obs_dim: int, act_dim: int, hidden: tuple[int, ...], activation: str = "relu") -> ValueOperator:
    """Q(s, a): MLP over cat(observation, action) (torchrl's MLP concatenates its inputs)."""
    return ValueOperator(
        MLP(in_features=obs_dim + act_dim, out_features=1, num_cells=list(hidden),
            activation_class=activation_class(activation)),
        in_keys=[OBS, ACTION],
    )


def make_actor_critic(obs_dim: int, act_dim: int, hidden: tuple[int, ...], activation: str = "relu"):
    return make_actor(obs_dim, act_dim, hidden, activation), make_qnet(obs_dim, act_dim, hidden, activation)
