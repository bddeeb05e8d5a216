"""On-board residual SAC, the paper's method: train for one battery of driving, then deploy.

    python -m pipeline.train                                  # RL-MAP, C-track, Turbo, 20 min of driving
    python -m pipeline.train controller=pp track=y_track tires=tpu seed=1 minutes=20
    python -m pipeline.train controller=none                  # E2E with the speed curriculum
    python -m pipeline.train resume=runs/<run dir>            # one more battery on the same run

The run directory holds the config, ``events.csv`` (every lap and violation of training),
``curricula.json``, ``learner/`` (replay buffer on disk, checkpoints, training metrics),
``baseline/`` and ``deploy/`` (deployment protocol runs of the base controller and of the
trained policy) and ``summary.json`` (``policy``, ``baseline``, ``train``), plus the figures.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import logging
import time
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from collectors.buffer import make_write_transforms
from collectors.transforms import HDRA
from pipeline.deploy import deploy_policy, deterministic_policy
from pipeline.evaluate import format_table, run_protocol, write_run
from pipeline.factory import make_car, make_controller, make_rl_config, make_rl_env, make_tires, make_track, make_vehicle
from pipeline.learner import LearnerConfig, load_checkpoint, run_async, run_sync
from pipeline.monitoring import TrainingMonitor
from pipeline.plots import LapProfile, plot_training
from losses.nstep_sac import make_actor_critic

log = logging.getLogger("pipeline.train")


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


def baseline_config(cfg: dict) -> dict:
    """The base controller to compare with: the residual base, or MAP for end-to-end runs."""
    if cfg["controller"]["name"] == "none":
        return OmegaConf.to_container(OmegaConf.load(Path(__file__).resolve().parents[1] / "conf/controller/map.yaml"))
    return cfg["controller"]


def deploy_baseline(cfg: dict, out: Path) -> dict:
    tires = make_tires(cfg["tires"])
    track = make_track(cfg["track"], tires)
    ctrl_cfg = baseline_config(cfg)
    car = make_car(cfg["env"], track, tires, seed=cfg["seed"] + 1000)
    controller = make_controller(ctrl_cfg, track, make_vehicle(cfg["env"]), tires)
    d = cfg["deploy_cfg"]
    trace, metrics = run_protocol(car, controller, track, d["clean_laps"], d["max_laps"], d["max_time"])
    label = ctrl_cfg["name"].upper()
    return write_run(out, trace, metrics, track, label, extra={"controller": ctrl_cfg["name"]})


def deploy_trained(cfg: dict, run_dir: Path, checkpoint: Path, reference: LapProfile | None) -> dict:
    """The trained policy through the protocol: deterministic actions at 15 Hz, fresh car."""
    d = cfg["deploy_cfg"]
    deploy_cfg = {**cfg, "rl": {**cfg["rl"], "rl_rate_hz": d["rl_rate_hz"]}}
    curricula = run_dir / "curricula.json"
    from envs.rl_env import Curricula

    env = make_rl_env(deploy_cfg, seed=cfg["seed"] + 2000,
                      curricula=Curricula.load(curricula) if curricula.is_file() else None)
    actor, _ = make_actor_critic(env.observation_space.shape[0], 2, tuple(cfg["sac"]["hidden"]))
    load_checkpoint(checkpoint, actor=actor)
    trace, metrics = deploy_policy(env, deterministic_policy(actor), d["clean_laps"], d["max_laps"], d["max_time"])
    name = "E2E" if env.cfg.mode == "e2e" else f"RL-{cfg['controller']['name'].upper()}"
    return write_run(run_dir / "deploy", trace, metrics, env.track, name, reference)


def read_events(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path) as f:
        return list(csv.DictReader(f))


@hydra.main(config_path="../conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    resuming = bool(cfg.resume)
    if resuming:
        run_dir = Path(cfg.resume).absolute()
        if not (run_dir / "config.yaml").is_file():
            raise SystemExit(f"resume: {run_dir} is not a training run directory (no config.yaml)")
        saved = OmegaConf.load(run_dir / "config.yaml")
        saved.minutes = cfg.minutes
        cfg = saved
    else:
        run_dir = Path(HydraConfig.get().runtime.output_dir).absolute()
        OmegaConf.save(cfg, run_dir / "config.yaml")
    plain = OmegaConf.to_container(cfg, resolve=True)
    t0 = time.time()

    baseline = None
    if cfg.baseline:
        baseline = json.loads((run_dir / "baseline" / "summary.json").read_text()) if (run_dir / "baseline/summary.json").is_file() \
            else deploy_baseline(plain, run_dir / "baseline")
    reference = LapProfile.load(run_dir / "baseline" / "best_lap.npz") if (run_dir / "baseline/best_lap.npz").is_file() else None

    # Training: one battery (cfg.minutes of driving) on top of whatever this run has driven before.
    curricula = run_dir / "curricula.json"
    driven_before = json.loads(curricula.read_text())["driven_s"] if curricula.is_file() else 0.0
    budget_s = driven_before + 60.0 * cfg.minutes
    lcfg = learner_config(plain)
    hdra = [HDRA(steps=cfg.algo.hdra_steps, penalty=cfg.rl.penalty)] if cfg.algo.hdra else []
    writes = make_write_transforms(hdra[0] if hdra else None, n_steps=cfg.algo.n_step, gamma=cfg.sac.gamma)
    env_kwargs = {"cfg": plain, "seed": cfg.seed, "run_dir": str(run_dir), "budget_s": budget_s}
    learner_dir = run_dir / "learner"
    ckpt = learner_dir / "checkpoint.pt"
    from collectors.env_factory import make_env

    monitor = TrainingMonitor(run_dir, budget_s, driven_before, logger=cfg.logger)
    try:
        if cfg.algo["async"]:
            train = run_async(make_env, learner_dir, cfg=lcfg, env_kwargs=env_kwargs, write_transforms=writes,
                              resume_from=ckpt if resuming and ckpt.is_file() else None,
                              resume_buffer=resuming, on_tick=monitor)
        else:
            train = run_sync(make_env, learner_dir, cfg=lcfg, env_kwargs=env_kwargs, write_transforms=writes)
    finally:
        monitor.close()
    driven = json.loads(curricula.read_text())["driven_s"] if curricula.is_file() else 0.0
    train_summary = {"minutes_driven": driven / 60.0, "env_steps": train["env_steps"], "updates": train["updates"],
                     "wall_s": time.time() - t0, "updates_per_s": train.get("updates_per_s"),
                     "env_steps_per_s": train.get("env_steps_per_s"), "utd": train.get("utd"),
                     "trainer_died": train.get("trainer_died", False)}

    summary = {"controller": cfg.controller.name, "track": cfg.track.name, "tires": cfg.tires.name, "seed": cfg.seed,
               "mode": "e2e" if cfg.controller.name == "none" else cfg.rl.mode, "train": train_summary}
    if cfg.deploy:
        policy = deploy_trained(plain, run_dir, ckpt, reference)
        summary["policy"] = {**policy, "T_min": driven / 60.0}
    if baseline is not None:
        summary["baseline"] = baseline
    summary["train"]["wall_s"] = time.time() - t0
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))

    events = read_events(run_dir / "events.csv")
    base_best = baseline["t_min"] if baseline else None
    plot_training(run_dir, events, f"{summary['mode']} {cfg.controller.name} on {cfg.track.name} ({cfg.tires.name})",
                  base_best, baseline_config(plain)["name"].upper())
    rows = []
    if "policy" in summary:
        rows.append(("E2E" if summary["mode"] == "e2e" else f"RL-{cfg.controller.name.upper()}", summary["policy"]))
    if baseline is not None:
        rows.append((baseline_config(plain)["name"].upper(), baseline))
    print(format_table(rows, f"{cfg.track.name}, {cfg.tires.name} tires: deployment after {driven / 60:.1f} min of driving"))
    if baseline is not None and "policy" in summary and baseline["t_mean"] and summary["policy"]["t_mean"]:
        print(f"t_mean {100 * (summary['policy']['t_mean'] / baseline['t_mean'] - 1):+.1f} % vs the base controller")
    print(f"training: {train['env_steps']} env steps, {train['updates']} updates, {train_summary['wall_s']:.0f} s wall")
    print(f"run directory: {run_dir}")


if __name__ == "__main__":
    main()
