"""The ``sac`` node of ``conf/train.yaml`` as a dataclass: field names are the YAML keys, the values
come from the YAML (the one source of the defaults), checked here."""
from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from typing import Any, Mapping

from envs.world import from_mapping

# sac.activation: name -> the torch.nn class of it (losses.networks); here without torch, for the input checks
ACTIVATIONS = {"relu": "ReLU", "elu": "ELU", "tanh": "Tanh", "silu": "SiLU", "gelu": "GELU", "leaky_relu": "LeakyReLU"}
UPDATE_MODES = ("fast_bf16", "torchrl")  # sac.update: the hand-written update (losses.sac_grads), or SACLoss + autograd


def cxx_compiler() -> str | None:
    """The C++ compiler inductor will call (``$CXX``, else ``g++``: its default on Linux), if it is installed."""
    return shutil.which(os.environ.get("CXX", "g++"))


@dataclass(frozen=True)
class SACConfig:
    """The learning side of the paper's hyperparameter table (``conf/train.yaml``, ``sac:``)."""

    lr: float
    gamma: float
    batch_size: int
    buffer_size: int
    hidden: tuple[int, ...]
    activation: str              # a torch.nn activation: relu, elu, tanh, leaky_relu, silu, gelu
    tau: float
    alpha_init: float
    target_entropy: float | str  # "auto" = -dim(action)
    warmup_frames: int           # frames in the buffer before the first update
    update: str                  # "fast_bf16" (the hand-written update) or "torchrl" (SACLoss and autograd)
    compile: bool                # torch.compile of the hand-written update (fast_bf16)
    critic_warmup_updates: int   # a run's first N updates train the critics only (the actor and alpha as loaded)

    @classmethod
    def from_mapping(cls, node: Mapping[str, Any]) -> "SACConfig":
        return from_mapping(cls, node, "sac")
