"""Async-SAC: an acting process and a training process, weights synced periodically.

    summary = run_async(env_factory, run_dir, cfg=LearnerConfig(), total_env_steps=20_000)
    summary = run_sync(env_factory, run_dir, cfg=LearnerConfig(), total_env_steps=20_000)

Processes (``run_async``, all ``spawn``, ``torch.set_num_threads(1)`` in each):

* orchestrator (the caller's process): builds the shared buffer, counters and the actor,
  starts the collector worker and the trainer, pushes the trainer's published actor weights
  into the collector (every ``sync_every_env_steps`` env steps in simulation, every
  ``sync_period_s`` seconds in realtime), watches both processes, logs, stops at the budget;
* acting process: TorchRL ``AsyncCollector`` worker (collectors/acting.py), steps the env and
  writes transitions into the buffer; the env calls ``counters.acting_step()`` in its step;
* training process: :func:`train_loop`: samples from the shared buffer, SAC update
  (losses/nstep_sac.py), ``counters.add_updates()``, publishes actor weights into a
  :class:`~collectors.sync.SharedWeights`, writes metrics (shared + ``train_metrics.csv``) and
  checkpoints: ``run_dir/checkpoint.pt`` every ``checkpoint_every_s`` and at exit, plus
  ``run_dir/checkpoints/ckpt_<updates>.pt`` on request (``counters.request_checkpoint()``).

If the trainer dies (exception, kill, OOM) the orchestrator logs it (exit code/signal + the
traceback the trainer wrote to ``run_dir/trainer_error.txt``), sets ``agent_enabled = 0`` (the
env then applies zero residual: base controller only) and ``backpressure = 0``, and keeps
collecting until the budget ends. If the acting process dies, the run stops
(:class:`~collectors.acting.ActingProcessDied`) after the trainer saved its checkpoint.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import logging
import os
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import torch
import torch.multiprocessing as mp
from tensordict import TensorDict

from collectors.acting import (ActingProcessDied, check_collector, make_collector, push_weights,
                               stop_collector)
from collectors.buffer import (UniformBatchSampler, buffer_ready, load_buffer,
                               make_replay_buffer, make_write_transforms, save_buffer)
from collectors.sync import SharedCounters, SharedWeights
from losses.nstep_sac import NStepSACLoss, SACUpdater, batch_tensors, make_actor_critic

log = logging.getLogger("pipeline.learner")

CHECKPOINT_NAME = "checkpoint.pt"  # latest trainer checkpoint: run_dir / CHECKPOINT_NAME


@dataclass
class LearnerConfig:
    obs_dim: int = 129
    act_dim: int = 2
    hidden: tuple[int, ...] = (256, 256)
    gamma: float = 0.96
    n_steps: int = 3
    lr: float = 3e-3
    tau: float = 0.005
    alpha_init: float = 1.0
    batch_size: int = 256
    buffer_size: int = 1_000_000
    warmup_frames: int = 1_000        # frames in the buffer before the first update
    init_random_frames: int = 0       # uniform random actions for the first frames (0: policy)
    loss_mode: str = "fast_bf16"      # see losses.nstep_sac.MODES
    fast_sample: bool = True          # collectors.buffer.UniformBatchSampler instead of rb.sample()
    # back-pressure / sync (simulation defaults keep the on-board 32 Hz / 10 Hz ratio)
    realtime: bool = False
    utd: float = 3.2
    actor_max_lead: float = 10.0      # env steps the actor may run ahead of updates / utd
    trainer_max_lead: float = 32.0    # updates the trainer may run ahead of utd * env steps
    sync_every_env_steps: int = 10    # sim: push weights into the acting policy this often
    sync_period_s: float = 1.0        # realtime: push weights this often (wall clock)
    publish_every_updates: int = 8    # trainer -> SharedWeights
    wait_timeout_s: float = 60.0       # a dead trainer is detected by the orchestrator, which lifts back-pressure
    trainer_hang_s: float = 120.0     # no trainer heartbeat this long -> treated as dead
    # bookkeeping
    metrics_every_updates: int = 100
    checkpoint_every_s: float = 300.0
    save_buffer_every_s: float = 300.0  # buffer metadata (len/cursor) for crash recovery; 0: off
    log_every_s: float = 10.0
    seed: int = 0
    trainer_join_s: float = 30.0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# ----------------------------------------------------------------------------------------------
# model / checkpoint helpers
# ----------------------------------------------------------------------------------------------
def build_learner(cfg: LearnerConfig):
    actor, qnet = make_actor_critic(cfg.obs_dim, cfg.act_dim, tuple(cfg.hidden))
    loss = NStepSACLoss(actor, qnet, gamma=cfg.gamma, alpha_init=cfg.alpha_init)
    updater = SACUpdater(loss, lr=cfg.lr, tau=cfg.tau, mode=cfg.loss_mode)
    return actor, loss, updater


def save_checkpoint(path: Path, actor, loss, updater, counters: SharedCounters | None,
                    cfg: LearnerConfig, extra: dict | None = None) -> Path:
    """actor, loss (actor + critics + target critics + log_alpha), optimizer(s), counters."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        "actor": actor.state_dict(),
        "loss": loss.state_dict(),
        "optimizer": updater.state_dict(),
        "log_alpha": loss.log_alpha.detach().clone(),
        "counters": counters.snapshot() if counters is not None else {},
        "config": cfg.to_dict(),
        "time": time.time(),
        **(extra or {}),
    }
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path: Path, actor=None, loss=None, updater=None) -> dict:
    state = torch.load(Path(path), map_location="cpu", weights_only=False)
    if loss is not None:
        loss.load_state_dict(state["loss"])
        loss.refresh_param_cache()
    if actor is not None:
        actor.load_state_dict(state["actor"])
    if updater is not None and "optimizer" in state:
        updater.load_state_dict(state["optimizer"])
    return state


# ----------------------------------------------------------------------------------------------
# training process
# ----------------------------------------------------------------------------------------------
class _MetricsCSV:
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


def make_sampler(rb, cfg: "LearnerConfig", fast: bool) -> Callable[[], Any]:
    """Batch source of the update: raw tensors for the fused update, TensorDicts for SACLoss."""
    if fast and cfg.fast_sample:
        return UniformBatchSampler(rb, cfg.batch_size)
    if fast:
        return lambda: batch_tensors(rb.sample())
    return rb.sample


def train_loop(rb, counters: SharedCounters, weights: SharedWeights, cfg: LearnerConfig,
               run_dir: Path, resume_from: Path | None = None) -> dict:
    """The training process body (also callable in-process for debugging)."""
    torch.set_num_threads(1)
    # Adam's exp_avg_sq drifts into fp32 denormals after a few hundred updates (checked:
    # 6.7 -> 9.1 ms/update without this); flushing them to zero is numerically harmless.
    torch.set_flush_denormal(True)
    torch.manual_seed(cfg.seed + 1)
    run_dir = Path(run_dir)
    actor, loss, updater = build_learner(cfg)
    if resume_from is not None:
        load_checkpoint(resume_from, actor=actor, loss=loss, updater=updater)
    else:
        _, w = weights.read()  # start from the acting policy's weights (copied in place, so the
        TensorDict.from_module(actor).data.update_(w)  # loss keeps sharing the actor's tensors)
    weights.publish(actor)
    ckpt_dir = run_dir / "checkpoints"
    metrics = _MetricsCSV(run_dir / "train_metrics.csv")
    fast = cfg.loss_mode.startswith("fast")

    while not counters.stop and not buffer_ready(rb, max(cfg.warmup_frames, cfg.batch_size)):
        counters.trainer_beat()
        time.sleep(0.01)
    counters.mark_train_start()
    sample = make_sampler(rb, cfg, fast)

    n = 0
    t_window, n_window = time.perf_counter(), 0
    sample_s = update_s = 0.0
    last_ckpt = time.monotonic()
    out = None
    try:
        while not counters.stop:
            req = counters.pending_checkpoint()
            if req or (time.monotonic() - last_ckpt > cfg.checkpoint_every_s):
                save_checkpoint(run_dir / CHECKPOINT_NAME, actor, loss, updater, counters, cfg)
                if req:
                    save_checkpoint(ckpt_dir / f"ckpt_{counters.updates:09d}.pt", actor, loss,
                                    updater, counters, cfg)
                    counters.checkpoint_done(req)
                last_ckpt = time.monotonic()
            if not counters.wait_for_actor(timeout=0.5):
                continue
            t0 = time.perf_counter()
            batch = sample()
            t1 = time.perf_counter()
            out = updater.step(batch)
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
                m = SACUpdater.metrics(out)
                vals = dataclasses.asdict(m)
                vals.update(updates_per_s=n_window / max(now - t_window, 1e-9),
                            sample_ms=1e3 * sample_s / n_window, update_ms=1e3 * update_s / n_window)
                counters.set_metrics(**vals)
                metrics.row({"time": time.time(), "updates": counters.updates,
                             "env_steps": counters.env_steps, **vals})
                t_window, n_window, sample_s, update_s = now, 0, 0.0, 0.0
    finally:
        weights.publish(actor)
        save_checkpoint(run_dir / CHECKPOINT_NAME, actor, loss, updater, counters, cfg)
        req = counters.pending_checkpoint()
        if req:
            counters.checkpoint_done(req)
        metrics.close()
    return {"updates": n}


def _trainer_entry(rb, counters, weights, cfg, run_dir, resume_from):
    """Process target: run :func:`train_loop`, leave the traceback in run_dir on failure."""
    try:
        train_loop(rb, counters, weights, cfg, run_dir, resume_from)
    except BaseException:
        Path(run_dir, "trainer_error.txt").write_text(traceback.format_exc())
        raise


def start_trainer(rb, counters, weights, cfg, run_dir, resume_from=None):
    ctx = mp.get_context("spawn")
    proc = ctx.Process(target=_trainer_entry, name="trainer",
                       args=(rb, counters, weights, cfg, Path(run_dir), resume_from), daemon=True)
    proc.start()
    return proc


# ----------------------------------------------------------------------------------------------
# orchestrator
# ----------------------------------------------------------------------------------------------
@dataclass
class RunState:
    """What the orchestrator sees each tick (passed to ``on_tick``)."""
    counters: SharedCounters
    collector: Any
    trainer: Any
    weights: SharedWeights
    run_dir: Path
    t_start: float
    syncs: int = 0
    sync_s: float = 0.0
    trainer_dead: bool = False
    trainer_report: str = ""
    last_pushed: Any = None  # the TensorDict of actor weights pushed last
    pushed_version: int = 0
    samples: list = field(default_factory=list)  # [first, first after 1 s, latest] (t, env_steps, updates)

    def sample(self, t: float, env_steps: int, updates: int) -> None:
        x = (t, env_steps, updates)
        if not self.samples:
            self.samples = [x, None, x]
        else:
            if self.samples[1] is None and t - self.samples[0][0] >= 1.0:
                self.samples[1] = x
            self.samples[2] = x


def _trainer_death_report(proc, run_dir: Path, hung: bool = False) -> str:
    code = proc.exitcode
    what = (f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}")
    msg = f"training process (pid {proc.pid}) died: {what}"
    if hung:
        msg = f"training process (pid {proc.pid}) hung (no heartbeat), terminated: {what}"
    err = Path(run_dir, "trainer_error.txt")
    if err.exists():
        msg += "\n" + err.read_text().strip()
    return msg


def _rates(samples) -> dict:
    """env_steps/s, updates/s and utd over the training phase (its first second dropped)."""
    if not samples or samples[0] is samples[2] or samples[0] == samples[2]:
        return {"env_steps_per_s": float("nan"), "updates_per_s": float("nan"), "utd": float("nan")}
    first, after1, last = samples
    (t0, e0, u0), (t1, e1, u1) = (after1 if after1 is not None and after1 != last else first), last
    dt = max(t1 - t0, 1e-9)
    return {"env_steps_per_s": (e1 - e0) / dt, "updates_per_s": (u1 - u0) / dt,
            "utd": (u1 - u0) / max(e1 - e0, 1), "measure_s": dt}


def run_async(env_factory: Callable, run_dir: Path | str, *, cfg: LearnerConfig | None = None,
              env_kwargs: dict | None = None, total_env_steps: int | None = None,
              max_wall_s: float | None = None, write_transforms: list | None = None,
              resume_from: Path | None = None, resume_buffer: bool = False,
              on_tick: Callable[[RunState], None] | None = None) -> dict:
    """Acting process + training process until ``total_env_steps`` or ``max_wall_s``.

    ``env_factory(counters=..., **env_kwargs) -> EnvBase`` (module-level; called in the acting
    process); the env must call ``counters.acting_step()`` once per step: back-pressure,
    ``agent_enabled``, and the step count that the budget and the sync schedule use.
    ``write_transforms``: the buffer's write chain (default ``make_write_transforms()`` = HDRA
    placeholder + MultiStepTransform(3, 0.96)). ``resume_from``: a trainer checkpoint (actor,
    critics, optimizers, counters); ``resume_buffer``: map ``run_dir/buffer`` in place.
    ``on_tick(state)``: called every orchestrator tick (~10 ms) with a :class:`RunState`
    (e.g. ``state.counters.request_checkpoint()``, ``state.counters.request_stop()``).
    Returns a summary dict (counts, rates, trainer death report, paths), also written to
    ``run_dir/summary.json``.
    """
    cfg = cfg or LearnerConfig()
    torch.set_num_threads(1)
    run_dir = Path(run_dir).absolute()
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "learner_config.json").write_text(json.dumps(cfg.to_dict(), indent=1))
    torch.manual_seed(cfg.seed)

    counters = SharedCounters(run_dir / "control.bin", utd=cfg.utd,
                              actor_max_lead=cfg.actor_max_lead,
                              trainer_max_lead=cfg.trainer_max_lead,
                              backpressure=not cfg.realtime, timeout_s=cfg.wait_timeout_s,
                              warmup_steps=max(cfg.warmup_frames, cfg.batch_size) + 32)
    if write_transforms is None:
        write_transforms = make_write_transforms(n_steps=cfg.n_steps, gamma=cfg.gamma)
    rb = make_replay_buffer(cfg.buffer_size, run_dir / "buffer", write_transforms,
                            batch_size=cfg.batch_size, existsok=resume_buffer)
    if resume_buffer:
        if (run_dir / "buffer" / "buffer_metadata.json").is_file():
            load_buffer(rb, run_dir / "buffer")
            log.info("run_async: resumed the buffer in place (%d frames)", len(rb))
        else:
            log.warning("run_async: no saved buffer in %s, starting empty", run_dir / "buffer")
    actor, _ = make_actor_critic(cfg.obs_dim, cfg.act_dim, tuple(cfg.hidden))
    if resume_from is not None:
        st = load_checkpoint(resume_from, actor=actor)
        counters.restore(st.get("counters", {}))
    weights = SharedWeights(actor)
    weights.publish(actor)
    err_file = run_dir / "trainer_error.txt"
    if err_file.exists():
        err_file.unlink()

    collector = make_collector(env_factory, actor, rb, counters=counters, env_kwargs=env_kwargs,
                               init_random_frames=cfg.init_random_frames or None)
    try:
        trainer = start_trainer(rb, counters, weights, cfg, run_dir, resume_from)
        collector.start()
    except BaseException:
        counters.request_stop()
        stop_collector(collector)
        raise
    state = RunState(counters, collector, trainer, weights, run_dir, time.monotonic())
    log.info("run_async: acting pid %s, trainer pid %s, run dir %s",
             [p.pid for p in collector.procs], trainer.pid, run_dir)

    pushed = weights.version
    next_sync_step = counters.env_steps + cfg.sync_every_env_steps
    next_sync_t = time.monotonic() + cfg.sync_period_s
    next_log = time.monotonic() + cfg.log_every_s
    next_buf = time.monotonic() + cfg.save_buffer_every_s if cfg.save_buffer_every_s else None
    poll = 0.02 if cfg.realtime else 0.01
    start_steps = counters.env_steps
    acting_error = None
    try:
        while True:
            now = time.monotonic()
            steps = counters.env_steps
            if total_env_steps is not None and steps - start_steps >= total_env_steps:
                break
            if max_wall_s is not None and now - state.t_start >= max_wall_s:
                break
            if counters.stop:  # e.g. requested by on_tick or another process
                break
            check_collector(collector)
            hung = (not state.trainer_dead and counters.train_start >= 0
                    and counters.trainer_heartbeat_age_s > cfg.trainer_hang_s)
            if not state.trainer_dead and (hung or not trainer.is_alive()):
                if hung:
                    trainer.terminate()
                    trainer.join(5)
                state.trainer_dead = True
                state.trainer_report = _trainer_death_report(trainer, run_dir, hung)
                counters.agent_enabled = 0
                counters.backpressure = False
                log.error("%s\n-> agent disabled (base controller only), collecting on", state.trainer_report)
            if counters.train_start >= 0 and not state.trainer_dead:
                state.sample(now, steps, counters.updates)
            due = (now >= next_sync_t) if cfg.realtime else (steps >= next_sync_step)
            if due and not state.trainer_dead:
                if weights.version > pushed:
                    t0 = time.perf_counter()
                    pushed, w = weights.read(state.last_pushed)
                    push_weights(collector, w)
                    state.last_pushed, state.pushed_version = w, pushed
                    state.sync_s += time.perf_counter() - t0
                    state.syncs += 1
                    counters.set_pushed_version(pushed)
                if cfg.realtime:
                    next_sync_t = now + cfg.sync_period_s
                else:
                    next_sync_step = steps + cfg.sync_every_env_steps
            if next_buf is not None and now >= next_buf:
                try:
                    save_buffer(rb)
                except RuntimeError:
                    pass
                next_buf = now + cfg.save_buffer_every_s
            if now >= next_log:
                m = counters.metrics()
                log.info("env_steps %d updates %d agent %d | q %.3f pi %.3f alpha %.3f H %.2f | %.0f upd/s",
                         steps, counters.updates, counters.agent_enabled, m["loss_qvalue"],
                         m["loss_actor"], m["alpha"], m["entropy"], m["updates_per_s"])
                next_log = now + cfg.log_every_s
            if on_tick is not None:
                on_tick(state)
            time.sleep(poll)
    except ActingProcessDied as e:
        acting_error = str(e)
        log.error("%s -> stopping the run", e)
    finally:
        counters.request_stop()
        if trainer.is_alive():
            trainer.join(cfg.trainer_join_s)
            if trainer.is_alive():
                trainer.terminate()
                trainer.join(5)
        stop_collector(collector)
        try:
            save_buffer(rb)
        except Exception as e:  # noqa: BLE001
            log.warning("buffer save failed: %s", e)
    wall = time.monotonic() - state.t_start
    summary = {
        "env_steps": counters.env_steps, "updates": counters.updates, "wall_s": wall,
        "buffer_len": len(rb), "syncs": state.syncs,
        "sync_ms_mean": 1e3 * state.sync_s / max(state.syncs, 1),
        "weights_version": weights.version, "pushed_version": pushed,
        "agent_enabled": counters.agent_enabled,
        "trainer_died": state.trainer_dead, "trainer_report": state.trainer_report,
        "trainer_exitcode": trainer.exitcode, "acting_error": acting_error,
        "metrics": counters.metrics(), "run_dir": str(run_dir),
        "checkpoint": str(run_dir / CHECKPOINT_NAME),
        **_rates(state.samples),
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    if acting_error is not None:
        raise ActingProcessDied(acting_error)
    return summary


def run_sync(env_factory: Callable, run_dir: Path | str, *, cfg: LearnerConfig | None = None,
             env_kwargs: dict | None = None, total_env_steps: int | None = None,
             max_wall_s: float | None = None, write_transforms: list | None = None) -> dict:
    """Ablation: acting and updating in one loop, one process (``utd`` updates per env step
    on average once the buffer holds ``warmup_frames``; no back-pressure, no weight sync:
    the collector acts with the trained actor itself)."""
    from torchrl.collectors import Collector

    cfg = cfg or LearnerConfig()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    torch.manual_seed(cfg.seed)
    run_dir = Path(run_dir).absolute()
    run_dir.mkdir(parents=True, exist_ok=True)
    counters = SharedCounters(run_dir / "control.bin", utd=cfg.utd, backpressure=False)
    if write_transforms is None:
        write_transforms = make_write_transforms(n_steps=cfg.n_steps, gamma=cfg.gamma)
    rb = make_replay_buffer(cfg.buffer_size, run_dir / "buffer", write_transforms,
                            batch_size=cfg.batch_size)
    actor, loss, updater = build_learner(cfg)
    env = env_factory(counters=counters, **(env_kwargs or {}))
    collector = Collector(env, actor, frames_per_batch=1, total_frames=-1, replay_buffer=rb,
                          init_random_frames=cfg.init_random_frames or None,
                          auto_register_policy_transforms=False)
    fast = cfg.loss_mode.startswith("fast")
    metrics = _MetricsCSV(run_dir / "train_metrics.csv")
    sample = make_sampler(rb, cfg, fast)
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
            if len(rb) >= max(cfg.warmup_frames, cfg.batch_size):
                counters.mark_train_start()
                samples.sample(now, steps, counters.updates)
                credit += cfg.utd
                while credit >= 1.0:
                    out = updater.step(sample())
                    counters.add_updates(1)
                    credit -= 1.0
                    if counters.updates % cfg.metrics_every_updates == 0:
                        vals = dataclasses.asdict(SACUpdater.metrics(out))
                        counters.set_metrics(**vals)
                        metrics.row({"time": time.time(), "updates": counters.updates,
                                     "env_steps": counters.env_steps, **vals})
    finally:
        metrics.close()
        save_checkpoint(run_dir / CHECKPOINT_NAME, actor, loss, updater, counters, cfg)
        collector.shutdown()
    summary = {"env_steps": counters.env_steps, "updates": counters.updates,
               "wall_s": time.monotonic() - t_start, "buffer_len": len(rb),
               "metrics": counters.metrics(), "run_dir": str(run_dir),
               "checkpoint": str(run_dir / CHECKPOINT_NAME), **_rates(samples.samples)}
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    return summary
