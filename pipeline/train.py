"""On-board residual SAC, the paper's method: train for one battery of driving, then deploy.

    python -m pipeline.train                                  # RL-MAP, C-track, Turbo, 20 min of driving
    python -m pipeline.train controller=pp track=y_track tires=tpu seed=1 minutes=20
    python -m pipeline.train controller=none batteries=3      # E2E, three batteries, deployed after each
    python -m pipeline.train transfer_track=y_track batteries=2   # C-track, then zero-shot and few-shot on the Y-track
    python -m pipeline.train resume=runs/<run dir>            # one more battery on the same run
    python -m pipeline.train -m +experiment=seeds             # one of the paper's sweeps (conf/experiment/)

The run directory holds the config, ``events.csv`` (every lap and violation of training),
``curricula.json``, ``learner/`` (replay buffer on disk, checkpoints, training metrics),
``baseline/`` and ``deploy/`` (deployment protocol runs of the base controller and of the
trained policy after the last battery; earlier deployments in ``deploy_<label>/``, other
tracks' and reference controllers' runs in ``baseline_<controller>_<track>/``) and
``summary.json`` (``policy``, ``baseline``, ``train``, and every battery, deployment and baseline),
rewritten after every stage, plus the figures. A run that raises leaves ``failure.json``.
"""
from __future__ import annotations

import logging
import multiprocessing
import os
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from pipeline.reporting.tables import format_table
from pipeline.runs.config import baseline_config, policy_name
from pipeline.runs.directory import read_events, write_failure
from pipeline.runs.figures import plot_training
from pipeline.runs.training import open_run, run

log = logging.getLogger("pipeline.train")


def parallel_runs(processes_per_run: int) -> int:
    """How many runs fit the CPUs this process may use, each keeping ``processes_per_run`` busy
    (the ``${parallel_runs:2}`` of ``conf/hydra/launcher/local.yaml``)."""
    return max(1, len(os.sched_getaffinity(0)) // int(processes_per_run))


OmegaConf.register_new_resolver("parallel_runs", parallel_runs, replace=True)


def print_result(summary: dict, cfg: DictConfig, run_dir: Path) -> None:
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
    """In a joblib worker of a multirun the default start method is loky's, which pickles a new
    process with cloudpickle and cannot carry the shared counters' mmap; give the run's acting
    and training processes the one they get in a plain ``python -m pipeline.train``: spawn, which
    torchrl sets at import where no start method is set yet."""
    if multiprocessing.get_start_method(allow_none=True) == "loky":
        multiprocessing.set_start_method("spawn", force=True)


@hydra.main(config_path="../conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    start_processes_as_a_plain_run()
    run_dir = Path(HydraConfig.get().runtime.output_dir).absolute()
    try:
        run_dir, cfg, summary = open_run(cfg, run_dir)
        summary = run(cfg, run_dir, summary)
    except Exception as e:
        # Hydra's multirun goes on with the other runs and fails the sweep at its end; the record
        # here is what pipeline.report lists
        log.error("run failed: %s (recorded in %s)", e, write_failure(run_dir, e))
        raise
    print_result(summary, cfg, run_dir)


if __name__ == "__main__":
    main()
