"""The stages of one training run: batteries of driving, each followed by a deployment.

A run drives ``batteries`` batteries of ``minutes`` each, one after the other in the same process
(the second and later ones resume the first: networks, optimizers, counters, replay buffer and
curricula), and deploys the policy after each of them (the paper's extended E2E run: three
batteries, compared after the first and the third). With ``transfer_track`` the first
battery is driven on the run's track, the policy is then deployed on the transfer track without
further training (zero-shot) and the remaining batteries are driven there (few-shot), as in the
paper's generalisation study. A plan is a plain list, so the main job and its tests share it.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Battery:
    """Drive one battery (``minutes`` of driving) on ``track``; ``number`` counts from 1 over the run's life."""

    number: int
    track: str


@dataclass(frozen=True)
class Deployment:
    """Deploy the current policy on ``track`` through the protocol, into ``dir`` of the run directory."""

    label: str
    track: str
    dir: str


def _label(n_on_track: int, transfer: bool) -> str:
    """A deployment's name: after how many batteries on its track, few-shot on a transfer track."""
    batteries = f"{n_on_track} battery" if n_on_track == 1 else f"{n_on_track} batteries"
    return ("few-shot, " + batteries if n_on_track > 1 else "few-shot") if transfer else batteries


def deploy_dir(label: str) -> str:
    """The directory of a deployment that is not the run's latest: ``deploy_zero_shot``, ``deploy_1_battery``."""
    return "deploy_" + label.replace(", ", "_").replace("-", "_").replace(" ", "_")


def plan(track: str, batteries: int, transfer_track: str | None = None, deploy: bool = True,
         history: tuple[str, ...] = ()) -> list[Battery | Deployment]:
    """The stages of a run that starts on ``track`` and has already driven batteries on the tracks
    in ``history`` (a resumed run; it continues on the track of its last battery).

    The run's latest deployment goes to ``deploy/``, earlier ones to :func:`deploy_dir`. A transfer
    applies to a fresh run only.
    """
    if batteries < 1:
        raise ValueError(f"batteries={batteries}: a run drives at least one battery")
    if transfer_track is not None and history:
        raise ValueError("transfer_track applies to a fresh run; a resumed run continues on its current track")
    if transfer_track == track:
        raise ValueError(f"transfer_track={transfer_track!r} is the track the run starts on")
    current = history[-1] if history else track
    stages: list[Battery | Deployment] = []
    driven = {t: history.count(t) for t in set(history)}
    for i in range(batteries):
        here = transfer_track if transfer_track is not None and i > 0 else current
        stages.append(Battery(len(history) + i + 1, here))
        driven[here] = driven.get(here, 0) + 1
        if deploy:
            label = _label(driven[here], here != track)
            stages.append(Deployment(label, here, deploy_dir(label)))
            if transfer_track is not None and i == 0:
                stages.append(Deployment("zero-shot", transfer_track, deploy_dir("zero-shot")))
    if deploy:
        last = max(i for i, s in enumerate(stages) if isinstance(s, Deployment))
        stages[last] = Deployment(stages[last].label, stages[last].track, "deploy")
    return stages
