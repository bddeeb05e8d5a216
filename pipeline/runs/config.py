"""A run's config beyond what the objects take: a run moved to another track, and the names and
baselines that tables use (a config group's built-in options and generated circuits are built in
``rl_env.factory``). The YAML in ``conf/`` holds every value; what is derived from it (E2E or
residual, the observation size) comes from ``rl_env.factory``."""
from __future__ import annotations

import os

from omegaconf import OmegaConf

from rl_env.factory import group_config, is_e2e, safety_mode


def parallel_runs(processes_per_run: int) -> int:
    """How many runs fit the CPUs this process may use, each keeping ``processes_per_run`` busy (the
    ``${parallel_runs:N}`` of ``conf/hydra/launcher/local.yaml`` and of evaluate sweeps)."""
    return max(1, len(os.sched_getaffinity(0)) // int(processes_per_run))


OmegaConf.register_new_resolver("parallel_runs", parallel_runs, replace=True)


def on_track(cfg: dict, track: str) -> dict:
    """The plain train config with its track replaced by the built-in ``track`` (unchanged if it is already there)."""
    if cfg["track"]["name"] == track:
        return cfg
    return {**cfg, "track": group_config("track", track)}


def baseline_config(cfg: dict) -> dict:
    """The base controller to compare with: the residual base, or MAP for end-to-end runs."""
    return group_config("controller", "map") if is_e2e(cfg) else cfg["controller"]


def policy_name(cfg: dict) -> str:
    """The trained policy's name in tables: RL-<base> or E2E."""
    return "E2E" if is_e2e(cfg) else f"RL-{cfg['controller']['name'].upper()}"


def deployment_safety(cfg: dict) -> dict:
    """The config a deployment runs with: ``deploy_cfg.safety`` (null: the training's ``safety``)."""
    name = cfg["deploy_cfg"].get("safety")
    if name is None or name == safety_mode(cfg):
        return cfg
    return {**cfg, "safety": group_config("safety", name)}


def safety_modes(cfg: dict) -> dict:
    """What guarded the car, for summary.json and the tables: in training and in the deployment."""
    return {"train": safety_mode(cfg), "deploy": safety_mode(deployment_safety(cfg))}
