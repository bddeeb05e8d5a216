"""The trainer's checkpoint: actor, critics, targets and entropy coefficient (the loss's state),
optimizer, counters and config. Written to a temporary file, synced, then renamed into place with
the one before kept as ``checkpoint.prev.pt``: a write interrupted at any byte (a kill, a full disk)
leaves a readable checkpoint, which :func:`read_checkpoint` falls back to."""
from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collectors.shared_state import SharedCounters

log = logging.getLogger("pipeline.learner")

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
    import torch  # here, not at the top: the commands' input checks import this module for CheckpointError

    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    if path.is_file():
        os.replace(path, previous(path))  # a kill between the two renames leaves the previous one
    os.replace(tmp, path)
    return path


def previous(path: Path) -> Path:
    """Where the checkpoint before the latest is kept: ``checkpoint.prev.pt``."""
    return path.with_suffix(".prev" + path.suffix)


class CheckpointError(RuntimeError):
    """Neither the checkpoint nor the one before it can be read."""


def read_checkpoint(path: Path) -> dict:
    """The latest readable checkpoint: ``path``, or the one before it if ``path`` is missing, cut
    short or corrupt (a write interrupted by a kill or a full disk), with a warning saying so."""
    import torch  # as in save_checkpoint

    path = Path(path)
    errors = []
    for candidate in (path, previous(path)):
        if not candidate.is_file():
            errors.append(f"{candidate.name}: missing")
            continue
        try:
            state = torch.load(candidate, map_location="cpu", weights_only=False)
        except Exception as e:  # noqa: BLE001 - any unreadable file: EOFError, RuntimeError, UnpicklingError
            errors.append(f"{candidate.name}: {type(e).__name__}: {e}".split("\n")[0])
            continue
        if candidate != path:
            log.warning("checkpoint %s is unreadable (%s): using the previous one, %s", path, errors[0], candidate.name)
        return state
    raise CheckpointError(f"no readable checkpoint in {path.parent}: " + "; ".join(errors))


NETWORK_KEYS = ("obs_dim", "act_dim")  # of a checkpoint's learner config; with sac.hidden and sac.activation


def check_networks(path: Path, config: dict) -> None:
    """A checkpoint's networks fit a learner config (its ``LearnerConfig.to_dict()``): the observation and
    action sizes, the hidden layers and the activation; else a one-line :class:`CheckpointError`."""
    saved = read_checkpoint(path).get("config") or {}
    want = {**{k: config[k] for k in NETWORK_KEYS}, "hidden": list(config["sac"]["hidden"]),
            "activation": config["sac"]["activation"]}
    got = {**{k: saved.get(k) for k in NETWORK_KEYS}, "hidden": list(saved.get("sac", {}).get("hidden") or []),
           "activation": saved.get("sac", {}).get("activation")}
    diff = [f"{k} {got[k]} (this run: {want[k]})" for k in want if got[k] != want[k]]
    if diff:
        raise CheckpointError(f"{path}: its networks do not fit this run: " + ", ".join(diff))


# Entries of SACLoss's state_dict that are settings, not learned: sac.target_entropy, sac.alpha_init and the
# value estimator's sac.gamma. A loaded checkpoint keeps the run's own (init_from with another target entropy).
LOSS_SETTINGS = ("_target_entropy", "alpha_init", "_value_estimator.")


def load_checkpoint(path: Path, actor=None, loss=None, updater=None) -> dict:
    """Load the latest readable checkpoint (see :func:`read_checkpoint`) into the given modules: the networks,
    the entropy coefficient and the optimizer; the loss's settings (:data:`LOSS_SETTINGS`) stay this run's."""
    state = read_checkpoint(path)
    if loss is not None:
        own = {k: v for k, v in loss.state_dict().items() if k.startswith(LOSS_SETTINGS)}
        loss.load_state_dict({**state["loss"], **own})
        loss.refresh_param_cache()
    if actor is not None:
        actor.load_state_dict(state["actor"])
    if updater is not None and "optimizer" in state:
        updater.load_state_dict(state["optimizer"])
    return state

