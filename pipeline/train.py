"""On-board residual SAC, the paper's method: train for one battery of driving, then deploy.

    python -m pipeline.train                                  # RL-MAP, C-track, Turbo, 20 min of driving
    python -m pipeline.train controller=pp track=y_track tires=tpu seed=1 minutes=20
    python -m pipeline.train controller=none batteries=3      # E2E, three batteries, deployed after each
    python -m pipeline.train transfer_track=y_track batteries=2   # C-track, then zero-shot and few-shot on the Y-track
    python -m pipeline.train resume=runs/<run dir>            # go on: an interrupted run, or one more battery
    python -m pipeline.train -m +experiment=seeds             # one of the paper's sweeps (conf/experiment/)

The run directory holds the config, ``events.csv`` (every lap and violation of training),
``curricula.json``, ``learner/`` (replay buffer on disk, checkpoints, training metrics),
``baseline/`` and ``deploy/`` (deployment protocol runs of the base controller and of the
trained policy after the last battery; earlier deployments in ``deploy_<label>/``, other
tracks' and reference controllers' runs in ``baseline_<controller>_<track>/``) and
``summary.json`` (``policy``, ``baseline``, ``train``, and every battery, deployment and baseline),
rewritten after every stage, plus the figures. A run that raises leaves ``failure.json``.
A fresh run's config is checked first (``pipeline.runs.validate``): bad input (a config value, a track,
raceline or tire file) ends in one line on stderr, ``pipeline.train: <problem>``, and exit status 2,
before any process starts, leaving no run directory behind.

Where things happen, top to bottom: ``pipeline.runs.runner`` opens (or resumes) the run and drives
its stages; a battery is ``pipeline.learner.orchestrator.run_async`` (the acting process:
``collectors.env_factory.make_env`` over ``rl_env.env.RacingEnv``; the training process:
``pipeline.learner.trainer.train_loop``, whose update is ``losses.updater.SACUpdater.step``); a
deployment is ``pipeline.runs.protocol``.
"""
from __future__ import annotations

import logging
import multiprocessing
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from pipeline.reporting.tables import format_table
from pipeline.runs.config import baseline_config, policy_name
from pipeline.runs.directory import read_events, write_failure
from pipeline.runs.errors import INPUT_ERRORS, input_error, one_line, remove_unused_run_dir
from pipeline.runs.validate import validate_train_config

# The run stack (torch, TorchRL, matplotlib: ~10 s to import on a slow CPU) is imported in main() once the config
# has passed its checks, so that bad input is reported in a second or two, not after the imports.

log = logging.getLogger("pipeline.train")


def print_result(summary: dict, cfg: DictConfig, run_dir: Path) -> None:
    from pipeline.runs.figures import plot_training

    plain = OmegaConf.to_container(cfg, resolve=True)
    first = next((b for b in summary.get("baselines", []) if b["dir"] == "baseline"), None)
    plot_training(run_dir, read_events(run_dir / "events.csv"),
                  f"{summary['mode']} {summary['controller']} on {summary['track']} ({summary['tires']})",
                  first["t_min"] if first else None, baseline_config(plain)["name"].upper())
    rows = [(f"{policy_name(plain)} ({d['label']}, {d['track']})", d) for d in summary["deployments"]]
    rows += [(f"{b['controller'].upper()} ({b['track']})", b) for b in summary.get("baselines", [])]
    print(format_table(rows, f"{summary['tires']} tires: deployments after {summary['train']['minutes_driven']:.1f} "
                             "min of driving"))
    policy, baseline = summary.get("policy"), summary.get("baseline")
    if policy and baseline and policy["t_mean"] and baseline["t_mean"]:
        print(f"t_mean {100 * (policy['t_mean'] / baseline['t_mean'] - 1):+.1f} % vs the base controller")
    t = summary["train"]
    print(f"training: {t['env_steps']} env steps, {t['updates']} updates, {t['wall_s']:.0f} s wall")
    print(f"run directory: {run_dir}")


def start_processes_as_a_plain_run() -> None:
    """Give the run's acting and training processes the start method they get in a plain ``python -m
    pipeline.train``: spawn, which torchrl sets at import where no start method is set yet. In a joblib
    worker of a multirun the default is loky's, which pickles a new process with cloudpickle and cannot
    carry the shared counters' mmap; in a multirun of one job at a time (``n_jobs=1``, the default on a
    2-core machine) the jobs run in the main process, where the default is fork, and the trainer's spawn
    context cannot take locks made in it."""
    if multiprocessing.get_start_method(allow_none=True) != "spawn":
        multiprocessing.set_start_method("spawn", force=True)


@hydra.main(config_path="../conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    start_processes_as_a_plain_run()
    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir).absolute()
    sweep = hydra_cfg.mode == RunMode.MULTIRUN  # a sweep's job: failure.json, and the sweep goes on
    started = False
    try:
        if not cfg.resume:  # a resumed run takes its saved config (pipeline.runs.runner.open_run)
            if isinstance(cfg.init_from, str):  # the saved config names the file wherever the run goes on
                cfg.init_from = str(Path(cfg.init_from).absolute())
            if isinstance(cfg.prior.data, str):
                cfg.prior.data = str(Path(cfg.prior.data).absolute())
            validate_train_config(OmegaConf.to_container(cfg, resolve=True))
        from pipeline.runs.runner import open_run, run

        run_dir, cfg, summary = open_run(cfg, run_dir, list(HydraConfig.get().overrides.task))
        started = True
        summary = run(cfg, run_dir, summary)
    except INPUT_ERRORS as e:
        if sweep or started:  # the record pipeline.report lists
            log.error("run failed: %s (recorded in %s)", one_line(e), write_failure(run_dir, e))
        if sweep:
            raise
        if not started:  # nothing ran: no run directory is left behind
            remove_unused_run_dir(run_dir)
        input_error(e)
    except Exception as e:
        # Hydra's multirun goes on with the other runs and fails the sweep at its end; the record
        # here is what pipeline.report lists
        log.error("run failed: %s (recorded in %s)", e, write_failure(run_dir, e))
        raise
    print_result(summary, cfg, run_dir)


if __name__ == "__main__":
    main()
