"""Async SAC: an acting process and a training process, weights synced periodically.

    summary = run_async(make_env, run_dir, cfg=learner_cfg, env_kwargs=..., write_transforms=...)

Processes (all ``spawn``, ``torch.set_num_threads(1)`` in each):

* orchestrator (the caller's process, this module): builds the shared buffer, counters and the
  actor, starts the collector worker and the trainer, pushes the trainer's published actor weights
  into the collector (every ``algo.sync_every_steps`` env steps in simulation, every
  ``algo.sync_period_s`` seconds in realtime), watches both processes, logs, stops at the budget;
* acting process: TorchRL ``AsyncCollector`` worker (``collectors/acting.py``), steps the env and
  writes transitions into the buffer; the env calls ``counters.acting_step()`` in its step;
* training process: ``pipeline/learner/trainer.py``: samples from the shared buffer, SAC update
  (``losses/``), ``counters.add_updates()``, publishes actor weights into a
  :class:`~collectors.shared_state.SharedWeights`, writes metrics (shared + ``train_metrics.csv``)
  and ``run_dir/checkpoint.pt``.

If the trainer dies (exception, kill, OOM) the orchestrator logs it (exit code/signal + the
traceback the trainer wrote to ``run_dir/trainer_error.txt``), sets ``agent_enabled = 0`` (the
env then applies zero residual: base controller only) and ``backpressure = 0``, and keeps
collecting until the budget ends. If the acting process dies, the run stops
(:class:`~collectors.acting.ActingProcessDied`) after the trainer saved its checkpoint.
"""
from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import torch

from collectors.acting import ActingProcessDied, check_collector, make_collector, push_weights, stop_collector
from collectors.buffer import make_replay_buffer, make_write_transforms, recover_buffer
from collectors.shared_state import SemaphoreLedger, SharedCounters, SharedWeights
from losses.networks import make_actor_critic
from pipeline.learner.checkpoint import CHECKPOINT_NAME, load_checkpoint
from pipeline.learner.config import LearnerConfig
from pipeline.learner.trainer import start_trainer

log = logging.getLogger("pipeline.learner")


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


def rates(samples) -> dict:
    """env_steps/s, updates/s and utd over the training phase (its first second dropped)."""
    if not samples or samples[0] is samples[2] or samples[0] == samples[2]:
        return {"env_steps_per_s": float("nan"), "updates_per_s": float("nan"), "utd": float("nan")}
    first, after1, last = samples
    (t0, e0, u0), (t1, e1, u1) = (after1 if after1 is not None and after1 != last else first), last
    dt = max(t1 - t0, 1e-9)
    return {"env_steps_per_s": (e1 - e0) / dt, "updates_per_s": (u1 - u0) / dt,
            "utd": (u1 - u0) / max(e1 - e0, 1), "measure_s": dt}


def run_async(env_factory: Callable, run_dir: Path | str, *, cfg: LearnerConfig,
              env_kwargs: dict | None = None, total_env_steps: int | None = None,
              max_wall_s: float | None = None, write_transforms: list | None = None,
              resume_from: Path | None = None, resume_buffer: bool = False, lock_dir: Path | None = None,
              init_from: Path | None = None, on_tick: Callable[[RunState], None] | None = None) -> dict:
    """Acting process + training process until ``total_env_steps`` or ``max_wall_s``.

    ``env_factory(counters=..., **env_kwargs) -> EnvBase`` (module-level; called in the acting
    process); the env must call ``counters.acting_step()`` once per step: back-pressure,
    ``agent_enabled``, and the step count that the budget and the sync schedule use.
    ``write_transforms``: the buffer's write chain (default ``make_write_transforms()`` = HDRA
    placeholder + MultiStepTransform(3, 0.96)). ``resume_from``: a trainer checkpoint (actor,
    critics, optimizers, counters); ``resume_buffer``: map ``run_dir/buffer`` in place, with every
    transition written before (``collectors.buffer.recover_buffer``); ``lock_dir``: the run directory
    the trainer holds (``collectors.run_lock.RunDirLock``). ``init_from``: without ``resume_from``, a
    checkpoint whose networks and entropy coefficient the run starts from (fresh optimizer, counters, buffer).
    ``on_tick(state)``: called every orchestrator tick (~10 ms) with a :class:`RunState`
    (e.g. ``state.counters.request_stop()``).
    Returns a summary dict (counts, rates, trainer death report, paths), also written to
    ``run_dir/summary.json``.
    """
    torch.set_num_threads(1)
    run_dir = Path(run_dir).absolute()
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "learner_config.json").write_text(json.dumps(cfg.to_dict(), indent=1))
    torch.manual_seed(cfg.seed)

    ledger = SemaphoreLedger(run_dir)
    if removed := ledger.clean():
        log.info("run_async: removed %d semaphores a killed earlier start left in /dev/shm", removed)
    semaphores = ledger.present()
    counters = SharedCounters(run_dir / "control.bin", utd=cfg.algo.utd,
                              actor_max_lead=cfg.algo.max_lead_steps,
                              trainer_max_lead=cfg.trainer_max_lead,
                              backpressure=not cfg.realtime, timeout_s=cfg.wait_timeout_s,
                              warmup_steps=max(cfg.sac.warmup_frames, cfg.sac.batch_size) + 32)
    if write_transforms is None:
        write_transforms = make_write_transforms(n_steps=cfg.algo.n_step, gamma=cfg.sac.gamma)
    rb = make_replay_buffer(cfg.sac.buffer_size, run_dir / "buffer", write_transforms,
                            batch_size=cfg.sac.batch_size, existsok=resume_buffer)
    recovered = dropped = 0
    if resume_buffer:
        recovered, dropped = recover_buffer(rb, run_dir / "buffer")
        log.info("run_async: the buffer goes on in place with %d transitions%s", recovered,
                 f"; {dropped} half-written by a killed process dropped" if dropped else "")
        # those transitions are (part of) the warm-up: the acting side runs ahead only for the rest, then waits for
        # the trainer, which on a loaded machine may take longer to start than a short resumed battery lasts
        counters.warmup_steps = max(counters.warmup_steps - recovered, 1)
    actor, _ = make_actor_critic(cfg.obs_dim, cfg.act_dim, cfg.sac.hidden, cfg.sac.activation)
    if resume_from is not None:
        st = load_checkpoint(resume_from, actor=actor)
        counters.restore(st.get("counters", {}))
    elif init_from is not None:
        load_checkpoint(init_from, actor=actor)
        log.info("run_async: networks and entropy coefficient from %s", init_from)
    weights = SharedWeights(actor)
    weights.publish(actor)
    err_file = run_dir / "trainer_error.txt"
    if err_file.exists():
        err_file.unlink()

    collector = make_collector(env_factory, actor, rb, counters=counters, env_kwargs=env_kwargs)
    try:
        trainer = start_trainer(rb, counters, weights, cfg, run_dir, resume_from, lock_dir,
                                init_from if resume_from is None else None)
        collector.start()
    except BaseException:
        counters.request_stop()
        stop_collector(collector)
        raise
    ledger.record(semaphores)  # what a SIGKILL of the whole group would leave behind
    state = RunState(counters, collector, trainer, weights, run_dir, time.monotonic())
    log.info("run_async: acting pid %s, trainer pid %s, run dir %s",
             [p.pid for p in collector.procs], trainer.pid, run_dir)

    pushed = weights.version
    next_sync_step = counters.env_steps + cfg.algo.sync_every_steps
    next_sync_t = time.monotonic() + cfg.algo.sync_period_s
    next_log = time.monotonic() + cfg.log_every_s
    poll = 0.02 if cfg.realtime else 0.01
    start_steps = counters.env_steps
    acting_error = None
    late_record = time.monotonic() + 10.0  # the worker and the trainer create some semaphores after they start
    try:
        while True:
            counters.main_beat()
            now = time.monotonic()
            if late_record is not None and now >= late_record:
                ledger.record(semaphores)
                late_record = None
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
                    next_sync_t = now + cfg.algo.sync_period_s
                else:
                    next_sync_step = steps + cfg.algo.sync_every_steps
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
    wall = time.monotonic() - state.t_start
    summary = {
        "env_steps": counters.env_steps, "updates": counters.updates, "wall_s": wall,
        "buffer_len": len(rb), "buffer_recovered": recovered, "buffer_dropped": dropped, "syncs": state.syncs,
        "sync_ms_mean": 1e3 * state.sync_s / max(state.syncs, 1),
        "weights_version": weights.version, "pushed_version": pushed,
        "agent_enabled": counters.agent_enabled,
        "trainer_died": state.trainer_dead, "trainer_report": state.trainer_report,
        "trainer_exitcode": trainer.exitcode, "acting_error": acting_error,
        "metrics": counters.metrics(), "run_dir": str(run_dir),
        "checkpoint": str(run_dir / CHECKPOINT_NAME),
        **rates(state.samples),
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    if acting_error is not None:
        raise ActingProcessDied(acting_error)
    return summary

