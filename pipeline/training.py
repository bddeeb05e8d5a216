"""The steps of a training run, each from the run's plain config: one battery of training, the
deployment protocol for the trained policy and for a classical controller. ``pipeline.train``
strings them together after the plan of ``pipeline.stages``."""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from collectors.buffer import make_write_transforms
from collectors.transforms import HDRA
from losses.nstep_sac import make_actor_critic
from pipeline.deploy import deploy_policy, deterministic_policy
from pipeline.evaluate import run_protocol, write_run
from pipeline.factory import make_car, make_controller, make_rl_config, make_rl_env, make_tires, make_track, make_vehicle
from pipeline.learner import LearnerConfig, load_checkpoint, run_async, run_sync
from pipeline.monitoring import TrainingMonitor
from pipeline.plots import LapProfile
from pipeline.stages import policy_name


def learner_config(cfg: dict) -> LearnerConfig:
    """The learning side of the config as the learner's dataclass."""
    sac, algo = cfg["sac"], cfg["algo"]
    rl = make_rl_config(cfg["rl"])
    obs_dim = dataclasses.replace(rl, mode="e2e").obs_size if cfg["controller"]["name"] == "none" else rl.obs_size
    return LearnerConfig(
        obs_dim=obs_dim, hidden=tuple(sac["hidden"]), gamma=sac["gamma"], n_steps=algo["n_step"], lr=sac["lr"],
        tau=sac["tau"], alpha_init=sac["alpha_init"], batch_size=sac["batch_size"], buffer_size=sac["buffer_size"],
        warmup_frames=sac["warmup_frames"], realtime=cfg["realtime"], utd=algo["utd"],
        actor_max_lead=algo["max_lead_steps"], sync_every_env_steps=algo["sync_every_steps"],
        sync_period_s=algo["sync_period_s"], seed=cfg["seed"],
        checkpoint_every_s=60.0 * cfg["checkpoint_every_min"] / (1.0 if cfg["realtime"] else 10.0),
    )


def driven_s(run_dir: Path) -> float:
    """Driving time of the run so far (all batteries), from its curricula."""
    curricula = run_dir / "curricula.json"
    return json.loads(curricula.read_text())["driven_s"] if curricula.is_file() else 0.0


def train_battery(cfg: dict, run_dir: Path, resume: bool) -> dict:
    """One battery (``cfg['minutes']`` of driving) on top of what the run has driven before; with
    ``resume`` the learner continues from the run's checkpoint and replay buffer. Returns the
    learner's summary with the battery's driving time and wall time."""
    if resume and not cfg["algo"]["async"]:
        raise ValueError("algo.async=false (the synchronous ablation) cannot resume: drive it as one battery "
                         "(minutes=<all of it>, batteries=1)")
    before = driven_s(run_dir)
    budget_s = before + 60.0 * cfg["minutes"]
    algo = cfg["algo"]
    hdra = HDRA(steps=algo["hdra_steps"], penalty=cfg["rl"]["penalty"]) if algo["hdra"] else None
    writes = make_write_transforms(hdra, n_steps=algo["n_step"], gamma=cfg["sac"]["gamma"])
    env_kwargs = {"cfg": cfg, "seed": cfg["seed"], "run_dir": str(run_dir), "budget_s": budget_s}
    learner_dir = run_dir / "learner"
    ckpt = learner_dir / "checkpoint.pt"
    from collectors.env_factory import make_env

    t0 = time.time()
    monitor = TrainingMonitor(run_dir, budget_s, before, logger=cfg["logger"])
    try:
        if algo["async"]:
            train = run_async(make_env, learner_dir, cfg=learner_config(cfg), env_kwargs=env_kwargs,
                              write_transforms=writes, resume_from=ckpt if resume and ckpt.is_file() else None,
                              resume_buffer=resume, on_tick=monitor)
        else:
            train = run_sync(make_env, learner_dir, cfg=learner_config(cfg), env_kwargs=env_kwargs,
                             write_transforms=writes)
    finally:
        monitor.close()
    return {**train, "driven_before_s": before, "driven_after_s": driven_s(run_dir), "wall_start": t0,
            "wall_end": time.time()}


def deploy_controller(cfg: dict, ctrl_cfg: dict, out: Path) -> dict:
    """A classical controller through the protocol on the config's track, on a fresh car."""
    tires = make_tires(cfg["tires"])
    track = make_track(cfg["track"], tires)
    car = make_car(cfg["env"], track, tires, seed=cfg["seed"] + 1000)
    controller = make_controller(ctrl_cfg, track, make_vehicle(cfg["env"]), tires)
    d = cfg["deploy_cfg"]
    trace, metrics = run_protocol(car, controller, track, d["clean_laps"], d["max_laps"], d["max_time"])
    return write_run(out, trace, metrics, track, ctrl_cfg["name"].upper(),
                     extra={"controller": ctrl_cfg["name"], "track": track.name})


def deploy_trained(cfg: dict, run_dir: Path, checkpoint: Path, reference: LapProfile | None,
                   out: Path | None = None) -> dict:
    """The trained policy through the protocol on the config's track: deterministic actions at
    15 Hz, fresh car; written to ``out`` (default ``run_dir/deploy``)."""
    from envs.rl_env import Curricula

    d = cfg["deploy_cfg"]
    deploy_cfg = {**cfg, "rl": {**cfg["rl"], "rl_rate_hz": d["rl_rate_hz"]}}
    curricula = run_dir / "curricula.json"
    env = make_rl_env(deploy_cfg, seed=cfg["seed"] + 2000,
                      curricula=Curricula.load(curricula) if curricula.is_file() else None)
    actor, _ = make_actor_critic(env.observation_space.shape[0], 2, tuple(cfg["sac"]["hidden"]))
    load_checkpoint(checkpoint, actor=actor)
    trace, metrics = deploy_policy(env, deterministic_policy(actor), d["clean_laps"], d["max_laps"], d["max_time"])
    return write_run(out or run_dir / "deploy", trace, metrics, env.track, policy_name(cfg), reference)
