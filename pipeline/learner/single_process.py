"""The synchronous ablation: acting and updating in one loop, one process (the paper's "Sync")."""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Callable

import torch

from collectors.buffer import make_replay_buffer, make_write_transforms
from collectors.shared_state import SharedCounters
from losses.updater import SACUpdater
from pipeline.learner.checkpoint import CHECKPOINT_NAME, save_checkpoint
from pipeline.learner.config import LearnerConfig
from pipeline.learner.orchestrator import RunState, rates
from pipeline.learner.trainer import MetricsCSV, build_learner, make_sampler


def run_sync(env_factory: Callable, run_dir: Path | str, *, cfg: LearnerConfig,
             env_kwargs: dict | None = None, total_env_steps: int | None = None,
             max_wall_s: float | None = None, write_transforms: list | None = None) -> dict:
    """Ablation: acting and updating in one loop, one process (``utd`` updates per env step
    on average once the buffer holds ``warmup_frames``; no back-pressure, no weight sync:
    the collector acts with the trained actor itself)."""
    from torchrl.collectors import Collector

    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    torch.manual_seed(cfg.seed)
    run_dir = Path(run_dir).absolute()
    run_dir.mkdir(parents=True, exist_ok=True)
    counters = SharedCounters(run_dir / "control.bin", utd=cfg.algo.utd, backpressure=False)
    if write_transforms is None:
        write_transforms = make_write_transforms(n_steps=cfg.algo.n_step, gamma=cfg.sac.gamma)
    rb = make_replay_buffer(cfg.sac.buffer_size, run_dir / "buffer", write_transforms,
                            batch_size=cfg.sac.batch_size)
    actor, loss, updater = build_learner(cfg)
    env = env_factory(counters=counters, **(env_kwargs or {}))
    collector = Collector(env, actor, frames_per_batch=1, total_frames=-1, replay_buffer=rb,
                          auto_register_policy_transforms=False)
    metrics = MetricsCSV(run_dir / "train_metrics.csv")
    sample = make_sampler(rb, cfg)
    credit, out = 0.0, None
    samples = RunState(counters, collector, None, None, run_dir, time.monotonic())
    t_start = time.monotonic()
    it = iter(collector)
    frames = 0
    try:
        while True:
            steps = max(counters.env_steps, frames)  # frames: for envs that do not count
            now = time.monotonic()
            if total_env_steps is not None and steps >= total_env_steps:
                break
            if max_wall_s is not None and now - t_start >= max_wall_s:
                break
            if counters.stop:  # e.g. the env's driving budget is spent
                break
            next(it)
            frames += 1
            if len(rb) >= max(cfg.sac.warmup_frames, cfg.sac.batch_size):
                counters.mark_train_start()
                samples.sample(now, steps, counters.updates)
                credit += cfg.algo.utd
                while credit >= 1.0:
                    out = updater.step(sample(), critic_only=counters.updates < cfg.sac.critic_warmup_updates)
                    counters.add_updates(1)
                    credit -= 1.0
                    if counters.updates % cfg.metrics_every_updates == 0:
                        vals = dataclasses.asdict(SACUpdater.metrics(out))
                        counters.set_metrics(**vals)
                        metrics.row({"time": time.time(), "updates": counters.updates,
                                     "env_steps": counters.env_steps, **vals})
    finally:
        metrics.close()
        save_checkpoint(run_dir / CHECKPOINT_NAME, actor, loss, updater, counters, cfg.to_dict())
        collector.shutdown()
    summary = {"env_steps": counters.env_steps, "updates": counters.updates,
               "wall_s": time.monotonic() - t_start, "buffer_len": len(rb),
               "metrics": counters.metrics(), "run_dir": str(run_dir),
               "checkpoint": str(run_dir / CHECKPOINT_NAME), **rates(samples.samples)}
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    return summary
