"""The policy at given minutes of driving (``deploy_at_min``): kept while the run trains, deployed with
the protocol after its battery, so that a run shows what the car had learnt after 5, 10, ... minutes of
driving and not only at the end (``+experiment=utd``: what a faster trainer buys in driving time).

A snapshot is the weights the trainer last published (what the acting policy gets at its next sync,
at most ``algo.sync_every_steps`` later) with the curricula of that moment, taken on the first monitor
tick at or after the minute (the driving time it was taken at is recorded: ~5 s later in simulation)."""
from __future__ import annotations

import os
from pathlib import Path

import torch


def snapshot_path(run_dir: Path, minutes: float) -> Path:
    """Where the policy at ``minutes`` of driving is kept: ``learner/policy_<m>min.pt``."""
    return Path(run_dir) / "learner" / f"policy_{minutes:g}min.pt"


def snapshot_dir(minutes: float) -> str:
    """The run's subdirectory of its deployment: ``deploy_<m>min``."""
    return f"deploy_{minutes:g}min"


class PolicySnapshots:
    """Called with the orchestrator's state and the driving time so far; saves each snapshot once.
    Minutes already saved (a resumed run) or outside this battery, ``(driven_before_s, budget_s)``, are
    not due: the end of a battery is its own deployment."""

    def __init__(self, run_dir: Path, minutes: list[float], driven_before_s: float, budget_s: float):
        self.run_dir = Path(run_dir)
        self.due = sorted(m for m in minutes if driven_before_s < 60.0 * m < budget_s
                          and not snapshot_path(run_dir, m).is_file())

    def __call__(self, state, driven_s: float, curricula: dict | None) -> None:
        """``driven_s`` and ``curricula`` from one read of curricula.json: the file moves on while the run drives."""
        while self.due and driven_s >= 60.0 * self.due[0]:
            minutes = self.due.pop(0)
            _, weights = state.weights.read()
            snapshot = {"actor": {k: v.clone() for k, v in weights.flatten_keys(".").items()},
                        "minutes": minutes, "driven_s": driven_s, "env_steps": state.counters.env_steps,
                        "updates": state.counters.updates,
                        "curricula": curricula}
            path = snapshot_path(self.run_dir, minutes)
            tmp = path.with_suffix(".tmp")
            torch.save(snapshot, tmp)
            os.replace(tmp, path)  # a kill mid-write leaves no half snapshot under the real name
