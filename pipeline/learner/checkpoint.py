"""The trainer's checkpoint: actor, critics, targets and entropy coefficient (the loss's state),
optimizer, counters and config, written atomically (a reader never sees half a file)."""
from __future__ import annotations

import os
import time
from pathlib import Path

import torch

from collectors.shared_state import SharedCounters

CHECKPOINT_NAME = "checkpoint.pt"  # latest trainer checkpoint: run_dir / CHECKPOINT_NAME


def save_checkpoint(path: Path, actor, loss, updater, counters: SharedCounters | None,
                    config: dict, extra: dict | None = None) -> Path:
    """actor, loss (actor + critics + target critics + log_alpha), optimizer(s), counters."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        "actor": actor.state_dict(),
        "loss": loss.state_dict(),
        "optimizer": updater.state_dict(),
        "log_alpha": loss.log_alpha.detach().clone(),
        "counters": counters.snapshot() if counters is not None else {},
        "config": config,
        "time": time.time(),
        **(extra or {}),
    }
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path: Path, actor=None, loss=None, updater=None) -> dict:
    state = torch.load(Path(path), map_location="cpu", weights_only=False)
    if loss is not None:
        loss.load_state_dict(state["loss"])
        loss.refresh_param_cache()
    if actor is not None:
        actor.load_state_dict(state["actor"])
    if updater is not None and "optimizer" in state:
        updater.load_state_dict(state["optimizer"])
    return state

