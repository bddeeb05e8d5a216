"""The ``sac`` node of ``conf/train.yaml`` as a dataclass: field names are the YAML keys, the values
come from the YAML (the one source of the defaults), checked here."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from typing import Any, Mapping


class ConfigError(ValueError):
    """A config node with missing or unknown keys."""


def from_mapping(cls, node: Mapping[str, Any], where: str):
    """``cls(**node)`` with a one-line error naming the missing or unknown keys of ``where``."""
    names = {f.name for f in fields(cls)}
    required = {f.name for f in fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
    unknown, missing = set(node) - names, required - set(node)
    if unknown or missing:
        parts = ([f"unknown key(s) {', '.join(sorted(unknown))}"] if unknown else []) + (
            [f"missing key(s) {', '.join(sorted(missing))}"] if missing else [])
        raise ConfigError(f"{where}: {'; '.join(parts)}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in node.items()})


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
    update: str                  # "fast_bf16" (the fused path) or "torchrl" (SACLoss itself)

    @classmethod
    def from_mapping(cls, node: Mapping[str, Any]) -> "SACConfig":
        return from_mapping(cls, node, "sac")
