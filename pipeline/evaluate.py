"""The paper's deployment protocol: drive until 20 violation-free flying laps, report the metrics.

    python -m pipeline.evaluate controller=map track=c_track tires=turbo [reference=<run dir>]
    python -m pipeline.evaluate policy=<training run dir> track=y_track tires=tpu   # a trained policy, zero-shot
    python -m pipeline.evaluate policy=pretrained/map_turbo.pt track=y_track        # a pretrained one
    python -m pipeline.evaluate policy=<run> deploy_safety=model safety.heading_margin=0.05   # under the model filter

Violations do not end the run: the controller drives back to the raceline and goes on; a run
that reaches ``max_laps`` flying laps without 20 clean ones ends with the verdict "capped".
Writes ``summary.json``, ``laps.csv``, ``best_lap.npz`` (a reference for other runs) and the
figures into the run directory (``hydra.run.dir=...`` chooses it).
"""
from __future__ import annotations

import json
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from envs.world import ConfigError
from pipeline.learner.checkpoint import CHECKPOINT_NAME, previous, read_checkpoint
from pipeline.reporting.tables import format_table
from pipeline.runs.config import deployment_safety, policy_name
from pipeline.runs.errors import INPUT_ERRORS, input_error, remove_unused_run_dir
from rl_env.factory import group_config, make_world, safety_config, safety_mode

# The protocol and the run stack (torch, TorchRL, matplotlib: ~10 s to import on a slow CPU) are imported once the
# input has passed its checks, so that bad input is reported in a second or two.


def policy_run(policy: str) -> tuple[Path, Path, dict]:
    """The run directory, the checkpoint and the run's config of ``policy=``: a training or pretraining run
    directory, its checkpoint file, or a pretrained checkpoint exported on its own (``pretrain.export``: its
    config in its provenance)."""
    path = Path(policy).absolute()
    if path.is_file():
        exported = read_checkpoint(path).get("provenance")
        if exported is not None:
            return path.parent, path, exported["config"]
    run = path.parents[1] if path.is_file() else path
    ckpt = path if path.is_file() else run / "learner" / CHECKPOINT_NAME
    if not (run / "config.yaml").is_file() or not (ckpt.is_file() or previous(ckpt).is_file()):
        raise ValueError(f"policy={policy}: not a training run directory with a checkpoint "
                         "(<run>/config.yaml and <run>/learner/checkpoint.pt), nor an exported pretrained checkpoint")
    return run, ckpt, OmegaConf.to_container(OmegaConf.load(run / "config.yaml"), resolve=True)


def evaluate_policy(cfg: DictConfig, run_dir: Path, settings: dict) -> dict:
    """The trained policy of ``cfg.policy`` through the protocol on this config's track, tires and car: the
    run's own base controller, observation and safety settings (``settings`` over its model filter's), its curricula
    frozen at their end-of-training values."""
    run, ckpt, trained = policy_run(cfg.policy)
    here = OmegaConf.to_container(cfg, resolve=True)
    c = {**trained, "track": here["track"], "tires": here["tires"], "env": here["env"], "seed": here["seed"],
         "deploy_cfg": {**trained["deploy_cfg"], "clean_laps": cfg.clean_laps, "max_laps": cfg.max_laps,
                        "max_time": cfg.max_time,
                        **({"safety": cfg.deploy_safety} if cfg.deploy_safety is not None else {})}}
    c = with_safety_settings(c, settings)
    if settings:
        safety_config(c)  # bad settings fail here, before the run stack loads
    from pipeline.runs.figures import LapProfile
    from pipeline.runs.runner import deploy_trained

    reference = LapProfile.load(Path(cfg.reference) / "best_lap.npz") if cfg.reference else None
    summary = deploy_trained(c, run, ckpt, reference, out=run_dir)
    summary.update({"controller": policy_name(c), "track": c["track"]["name"], "tires": c["tires"]["name"],
                    "seed": cfg.seed, "policy": str(ckpt), **({"safety_settings": settings} if settings else {})})
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def safety_settings(safety: dict, overrides: list[str]) -> dict:
    """The model filter's settings this deployment sets over its own: those typed on the command line
    (``safety.<key>=`` among Hydra's ``overrides``, also with ``+``), even where they equal conf/safety/model.yaml's,
    and those a config file (an experiment's arm, conf/zero_shot/) sets away from model.yaml's."""
    keys = [o.split("=", 1)[0].lstrip("+~") for o in overrides]
    if "safety" in keys:
        raise ConfigError(f"safety={safety['name']}: choose the deployment's guard with deploy_safety=, not safety=")
    typed = {k[len("safety."):] for k in keys if k.startswith("safety.")}
    defaults = group_config("safety", "model")
    return {k: v for k, v in safety.items() if k in typed or (k != "name" and v != defaults.get(k))}


def with_safety_settings(cfg: dict, settings: dict) -> dict:
    """The config to deploy ``cfg`` with: its deployment's model filter with ``settings`` over its own (the training's
    ``safety`` is replaced; evaluate records only the deployment's); a ``ConfigError`` where it has no model filter."""
    if not settings:
        return cfg
    deployed = deployment_safety(cfg)
    if safety_mode(deployed) != "model":
        keys = ", ".join(f"safety.{k}" for k in settings)
        raise ConfigError(f"{keys}: this deployment has no model filter (safety={safety_mode(deployed)}); "
                          "add deploy_safety=model")
    return {**deployed, "safety": {**deployed["safety"], **settings},
            "deploy_cfg": {**cfg["deploy_cfg"], "safety": None}}


def evaluate_config(cfg: DictConfig, run_dir: Path, overrides: list[str]) -> dict:
    """Build everything from the config, run the protocol, write the run directory."""
    settings = safety_settings(OmegaConf.to_container(cfg.safety, resolve=True), overrides)
    if cfg.policy:
        return evaluate_policy(cfg, run_dir, settings)
    if cfg.deploy_safety is not None or settings:
        what = f"deploy_safety={cfg.deploy_safety}" if cfg.deploy_safety is not None else ", ".join(f"safety.{k}" for k in settings)
        raise ConfigError(f"{what}: a classical controller drives unguarded; it applies with policy=")
    world = make_world(cfg, seed=cfg.seed)
    from pipeline.runs.figures import LapProfile
    from pipeline.runs.protocol import run_protocol, write_run

    tires, track, car, controller = world.tires, world.track, world.car, world.controller
    trace, metrics = run_protocol(car, controller, track, cfg.clean_laps, cfg.max_laps, cfg.max_time)
    reference = LapProfile.load(Path(cfg.reference) / "best_lap.npz") if cfg.reference else None
    label = cfg.controller.name.upper()
    extra = {"controller": cfg.controller.name, "track": track.name, "tires": tires.name, "seed": cfg.seed}
    return write_run(run_dir, trace, metrics, track, label, reference, extra)


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        summary = evaluate_config(cfg, run_dir, list(HydraConfig.get().overrides.task))
    except INPUT_ERRORS as e:
        remove_unused_run_dir(run_dir)
        input_error(e, "pipeline.evaluate")
    name = summary["controller"] if cfg.policy else summary["controller"].upper()
    print(format_table([(name, summary)],
                       f"{summary['track']}, {summary['tires']} tires ({cfg.clean_laps} clean laps wanted)"))
    if summary["verdict"] != "ok":
        print(f"capped: only {summary['laps_clean']} clean laps in {summary['n_laps']} flying laps")
    print(f"run directory: {run_dir}")


if __name__ == "__main__":
    main()
