"""The training process: sample from the shared buffer, one SAC update, publish the actor's weights.

    for each update:  batch = sample()  ->  updater.step(batch)  ->  counters.add_updates(1)

It waits for the buffer's warm-up, keeps to the on-board ratio of updates per env step (the
back-pressure of ``collectors.shared_state``), in realtime mode to ``algo.update_rate_hz`` on the
wall clock, and checkpoints every ``checkpoint_every_min`` of driving and at exit.
"""
from __future__ import annotations

import csv
import dataclasses
import time
import traceback
from pathlib import Path
from typing import Any, Callable

import torch
import torch.multiprocessing as mp
from tensordict import TensorDict

from collectors.buffer import PriorMixSampler, UniformBatchSampler, buffer_ready, load_prior
from collectors.run_lock import RunDirLock
from collectors.shared_state import SharedCounters, SharedWeights
from losses import make_sac
from losses.updater import SACUpdater
from pipeline.learner.checkpoint import CHECKPOINT_NAME, load_checkpoint, save_checkpoint
from pipeline.learner.config import LearnerConfig


def build_learner(cfg: LearnerConfig):
    """actor, loss and updater of ``cfg.sac`` for the environment's observation size."""
    return make_sac(cfg.sac, cfg.obs_dim, cfg.act_dim)


class MetricsCSV:
    """``train_metrics.csv``: the trainer's losses, entropy and rates, one row every few updates."""

    FIELDS = ("time", "updates", "env_steps", "loss_actor", "loss_qvalue", "loss_alpha", "alpha",
              "entropy", "updates_per_s", "sample_ms", "update_ms")

    def __init__(self, path: Path):
        new = not path.exists()
        self._f = open(path, "a", newline="")
        self._w = csv.writer(self._f)
        if new:
            self._w.writerow(self.FIELDS)

    def row(self, values: dict) -> None:
        self._w.writerow([values.get(k, "") for k in self.FIELDS])
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def make_sampler(rb, cfg: LearnerConfig, updates_done: int = 0) -> Callable[[], Any]:
    """Batch source of the update: raw tensors for the fused update, TensorDicts for SACLoss; with ``cfg.prior``,
    its share of each batch from the prior data (``updates_done``: where a resumed run is in its schedule)."""
    if cfg.sac.update == "torchrl":
        return rb.sample
    sample = UniformBatchSampler(rb, cfg.sac.batch_size)
    if cfg.prior is None:
        return sample
    return PriorMixSampler(sample, load_prior(cfg.prior.data, cfg.obs_dim), cfg.prior.fraction, cfg.prior.updates,
                           done=updates_done)


class RateLimit:
    """At most ``hz`` calls of :meth:`wait` per second of wall time (None: no limit)."""

    def __init__(self, hz: float | None):
        self.period = 1.0 / hz if hz else 0.0
        self._next = time.monotonic()

    def wait(self) -> None:
        if not self.period:
            return
        now = time.monotonic()
        if now < self._next:
            time.sleep(self._next - now)
        self._next = max(self._next + self.period, now - self.period)  # no burst after a stall


def train_loop(rb, counters: SharedCounters, weights: SharedWeights, cfg: LearnerConfig,
               run_dir: Path, resume_from: Path | None = None, init_from: Path | None = None) -> dict:
    """The training process body (also callable in-process for debugging); ``init_from``: networks and
    entropy coefficient from a checkpoint, a fresh optimizer."""
    torch.set_num_threads(1)
    # Adam's exp_avg_sq drifts into fp32 denormals after a few hundred updates (checked:
    # 6.7 -> 9.1 ms/update without this); flushing them to zero is numerically harmless.
    torch.set_flush_denormal(True)
    torch.manual_seed(cfg.seed + 1)
    run_dir = Path(run_dir)
    actor, loss, updater = build_learner(cfg)
    if resume_from is not None:
        load_checkpoint(resume_from, actor=actor, loss=loss, updater=updater)
    elif init_from is not None:
        load_checkpoint(init_from, actor=actor, loss=loss)
    else:
        _, w = weights.read()  # start from the acting policy's weights (copied in place, so the
        TensorDict.from_module(actor).data.update_(w)  # loss keeps sharing the actor's tensors)
    weights.publish(actor)
    updater.warm_up(cfg.sac.batch_size, cfg.obs_dim, cfg.act_dim)  # compiles while the actor fills the buffer
    metrics = MetricsCSV(run_dir / "train_metrics.csv")

    while not counters.stop and not counters.main_gone and not buffer_ready(rb, max(cfg.sac.warmup_frames,
                                                                                     cfg.sac.batch_size)):
        counters.trainer_beat()
        time.sleep(0.01)
    counters.mark_train_start()
    sample = make_sampler(rb, cfg, counters.updates)
    rate = RateLimit(cfg.algo.update_rate_hz if cfg.realtime else None)
    # checkpoints every checkpoint_every_s of driving: env steps at the RL rate
    ckpt_every_steps = max(1, round(cfg.checkpoint_every_s * cfg.rl_rate_hz))
    next_ckpt = counters.env_steps + ckpt_every_steps

    n = 0
    t_window, n_window = time.perf_counter(), 0
    sample_s = update_s = 0.0
    try:
        while not counters.stop and not counters.main_gone:  # an orphan (the main process died) stops
            if counters.env_steps >= next_ckpt:
                save_checkpoint(run_dir / CHECKPOINT_NAME, actor, loss, updater, counters, cfg.to_dict())
                next_ckpt = counters.env_steps + ckpt_every_steps
            if not counters.wait_for_actor(timeout=0.5):
                continue
            rate.wait()
            t0 = time.perf_counter()
            batch = sample()
            t1 = time.perf_counter()
            out = updater.step(batch, critic_only=counters.updates < cfg.sac.critic_warmup_updates)
            t2 = time.perf_counter()
            sample_s += t1 - t0
            update_s += t2 - t1
            n += 1
            n_window += 1
            counters.add_updates(1)
            if n % cfg.publish_every_updates == 0:
                weights.publish(actor)
            if n % cfg.metrics_every_updates == 0:
                now = time.perf_counter()
                vals = dataclasses.asdict(SACUpdater.metrics(out))
                vals.update(updates_per_s=n_window / max(now - t_window, 1e-9),
                            sample_ms=1e3 * sample_s / n_window, update_ms=1e3 * update_s / n_window)
                counters.set_metrics(**vals)
                metrics.row({"time": time.time(), "updates": counters.updates,
                             "env_steps": counters.env_steps, **vals})
                t_window, n_window, sample_s, update_s = now, 0, 0.0, 0.0
    finally:
        weights.publish(actor)
        save_checkpoint(run_dir / CHECKPOINT_NAME, actor, loss, updater, counters, cfg.to_dict())
        metrics.close()
    return {"updates": n}


def _trainer_entry(rb, counters, weights, cfg, run_dir, resume_from, lock_dir, init_from=None):
    """Process target: run :func:`train_loop`, leave the traceback in run_dir on failure."""
    hold = RunDirLock.join(lock_dir) if lock_dir is not None else None  # noqa: F841 - open while training
    try:
        train_loop(rb, counters, weights, cfg, run_dir, resume_from, init_from)
    except BaseException:
        Path(run_dir, "trainer_error.txt").write_text(traceback.format_exc())
        raise


def start_trainer(rb, counters, weights, cfg, run_dir, resume_from=None, lock_dir=None, init_from=None):
    """The training process (spawn); ``lock_dir``: the run directory it holds (``RunDirLock``)."""
    ctx = mp.get_context("spawn")
    proc = ctx.Process(target=_trainer_entry, name="trainer",
                       args=(rb, counters, weights, cfg, Path(run_dir), resume_from, lock_dir, init_from), daemon=True)
    proc.start()
    return proc
