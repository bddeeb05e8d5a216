"""The on-board system over ROS 2 from one Python command (no ``ros2 launch``, no colcon workspace).

    python -m pipeline.ros_run controller=map                  # train on the car, as pipeline.train does
    python -m pipeline.ros_run controller=map resume=runs/ros/train/<run>   # one more battery
    python -m pipeline.ros_run task=deploy run_dir=runs/ros/train/<run>     # drive a trained checkpoint

``task=train`` is :func:`pipeline.train.main` with ``env=ros`` and ``realtime=true``: the same run
directory, baseline and deployment protocols, checkpoints, resume and metrics. Its acting process
holds the car's rclpy node and executor thread (``envs.ros.car.RosCar``); the trainer and this
process are as in simulation. This process adds a :class:`~envs.ros.guard.DriveGuard`: should the
acting process die (found within the orchestrator's 20 ms poll) or hang (no command for
``guard_timeout_s``), it stops the car, and its final stop is the last command of the run.
The acting process's car halts itself as soon as the run is stopping (budget spent, Ctrl-C, SIGTERM,
an error, or the trainer dying: on the car the run then ends instead of driving on without learning).

To try it without a car, start the simulator bridge first: ``python -m envs.ros.sim_node``.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from collectors.acting import acting_death_handler
from envs.ros.config import RosConfig
from envs.ros.runtime import RosUnavailable, exit_on_sigterm, require_ros
from pipeline import train
from pipeline.reporting.tables import format_table
from pipeline.runs.config import policy_name
from pipeline.runs.figures import LapProfile
from pipeline.runs.runner import deploy_trained

log = logging.getLogger("pipeline.ros_run")


def deploy_config(run_dir: Path, cfg: DictConfig) -> dict:
    """A training run's config, with this command's car (``env``) and deployment settings."""
    if not (run_dir / "config.yaml").is_file():
        raise SystemExit(f"task=deploy: {run_dir} is not a training run directory (no config.yaml)")
    saved = OmegaConf.to_container(OmegaConf.load(run_dir / "config.yaml"), resolve=True)
    current = OmegaConf.to_container(cfg, resolve=True)
    return {**saved, "env": current["env"], "deploy_cfg": current["deploy_cfg"], "realtime": True}


def deploy(cfg: DictConfig, out: Path) -> dict:
    """The deployment protocol with the trained policy of ``cfg.run_dir``; results go to ``out/deploy``."""
    if not cfg.run_dir:
        raise SystemExit("task=deploy needs run_dir=<training run directory>")
    src = Path(cfg.run_dir).absolute()
    plain = deploy_config(src, cfg)
    checkpoint = src / "learner" / "checkpoint.pt"
    if not checkpoint.is_file():
        raise SystemExit(f"task=deploy: no checkpoint at {checkpoint}")
    out.mkdir(parents=True, exist_ok=True)
    ref = src / "baseline" / "best_lap.npz"
    summary = deploy_trained(plain, src, checkpoint, LapProfile.load(ref) if ref.is_file() else None, out / "deploy")
    (out / "summary.json").write_text(json.dumps({"checkpoint": str(checkpoint), "policy": summary}, indent=2))
    print(format_table([(policy_name(plain), summary)], f"{plain['track']['name']}, {plain['tires']['name']} tires: "
                                                        f"deployment of {checkpoint}"))
    print(f"run directory: {out}")
    return summary


@hydra.main(config_path="../conf", config_name="ros_run", version_base="1.3")
def main(cfg: DictConfig) -> None:
    if cfg.env.name != "ros":
        raise SystemExit("pipeline.ros_run drives the ROS car (env=ros); for the simulator: python -m pipeline.train")
    if cfg.task not in ("train", "deploy"):
        raise SystemExit(f"task={cfg.task!r}: use task=train or task=deploy")
    try:
        require_ros()
    except RosUnavailable as e:
        raise SystemExit(str(e)) from e
    exit_on_sigterm()
    from envs.ros.guard import DriveGuard

    guard = DriveGuard(RosConfig.from_mapping(OmegaConf.to_container(cfg.env.ros, resolve=True)))
    with guard, acting_death_handler(guard.stop_now):
        if cfg.task == "deploy":
            deploy(cfg, Path(HydraConfig.get().runtime.output_dir).absolute())
        else:
            train.main(cfg)


if __name__ == "__main__":
    main()
