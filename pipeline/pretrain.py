"""A generalist residual policy, pretrained in simulation over many tracks and cars, for on-board fine-tuning.

    python -m pipeline.pretrain                                   # residual MAP, Turbo tires, 2 local workers
    python -m pipeline.pretrain pretrain.env_steps=200000 pretrain.export=pretrained/my_car.pt
    python -m pipeline.pretrain pretrain.ray.address=auto pretrain.workers=32   # on a Ray cluster
    python -m pipeline.pretrain resume=pretrained/runs/<run dir> [pretrain.env_steps=...]   # go on
    python -m pipeline.pretrain init_from=pretrained/map_turbo.pt tires=<yours> pretrain.max_wall_min=20   # from a checkpoint
    python -m pipeline.train init_from=<run dir>/learner/checkpoint.pt    # fine-tune on board from it
    python -m pipeline.train init_from=pretrained/my_car.pt prior.data=pretrained/my_car.prior.pt   # with its prior data
    python -m pipeline.evaluate policy=<run dir> track=y_track            # deploy it zero-shot

``conf/pretrain.yaml`` composes ``conf/train.yaml`` (the nominal car, tires, base controller, rl, sac,
algo) and adds ``pretrain``: env steps, UTD, workers, the track pool and the randomisation ranges.
The run directory holds ``config.yaml``, ``provenance.json`` (command, commit, config, tracks and
ranges, env steps, wall time) and ``learner/`` (checkpoint, replay buffer on disk, metrics). Bad input
ends in one line, ``pipeline.pretrain: <problem>``, exit status 2.

Where things happen: ``pipeline.learner.pretraining.pretrain`` (the learner loop),
``collectors.parallel`` (the workers), ``rl_env.domains`` (a new track and car every episode).
"""
from __future__ import annotations

import logging
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from envs.world import ConfigError
from pipeline.learner.pretraining import pretrain, prior_path
from pipeline.runs.errors import INPUT_ERRORS, input_error, remove_unused_run_dir
from pipeline.runs.validate import validate_pretrain_config
from pipeline.train import start_processes_as_a_plain_run

log = logging.getLogger("pipeline.pretrain")


def open_pretraining(cfg: DictConfig, run_dir: Path) -> tuple[Path, dict, bool]:
    """The run directory, its plain config and whether it resumes: a fresh run saves its config; ``resume=<dir>``
    goes on with that run's config, to the command line's ``pretrain.env_steps`` and ``max_wall_min``, exported
    to its ``pretrain.export`` (with ``pretrain.export_prior`` transitions beside it)."""
    if not cfg.resume:
        plain = OmegaConf.to_container(cfg, resolve=True)
        validate_pretrain_config(plain)
        OmegaConf.save(cfg, run_dir / "config.yaml", resolve=True)
        return run_dir, plain, False
    resumed = Path(cfg.resume).absolute()
    if not (resumed / "config.yaml").is_file() or not (resumed / "learner" / "checkpoint.pt").is_file():
        raise ConfigError(f"resume={cfg.resume}: not a pretraining run directory (config.yaml, learner/checkpoint.pt)")
    saved = OmegaConf.to_container(OmegaConf.load(resumed / "config.yaml"), resolve=True)
    saved["pretrain"]["env_steps"] = cfg.pretrain.env_steps
    saved["pretrain"]["export"] = cfg.pretrain.export
    saved["pretrain"]["export_prior"] = cfg.pretrain.export_prior
    saved["pretrain"]["max_wall_min"] = cfg.pretrain.max_wall_min
    validate_pretrain_config(saved)
    return resumed, saved, True


@hydra.main(config_path="../conf", config_name="pretrain", version_base="1.3")
def main(cfg: DictConfig) -> None:
    start_processes_as_a_plain_run()
    run_dir = Path(HydraConfig.get().runtime.output_dir).absolute()
    try:
        run_dir, plain, resume = open_pretraining(cfg, run_dir)
    except INPUT_ERRORS as e:
        remove_unused_run_dir(run_dir)
        input_error(e, "pipeline.pretrain")
    try:
        record = pretrain(plain, run_dir, resume)
    except ConfigError as e:  # e.g. pretrain.ray.address without Ray installed
        input_error(e, "pipeline.pretrain")
    print(f"pretrained: {record['env_steps']} env steps, {record['updates']} updates on {len(record['tracks'])} tracks, "
          f"{record['wall_s'] / 60:.1f} min wall ({record['collector']}, {record['workers']} workers)")
    export = plain["pretrain"]["export"]
    print(f"checkpoint: {run_dir / 'learner' / 'checkpoint.pt'}" + (f"; exported to {export}" if export else "")
          + (f", prior data to {prior_path(Path(export))}" if export and plain["pretrain"]["export_prior"] else ""))


if __name__ == "__main__":
    main()
