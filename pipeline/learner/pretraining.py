"""Pretraining a generalist policy in simulation: SAC with the networks, loss, updater and replay buffer
of on-board training, over many simulator instances at once (``collectors.parallel``), every episode in
another domain (``rl_env.domains``).

The learner runs in this process, like TorchRL's ``sota-implementations/sac``: after each worker's
batch it writes the batch into the buffer (each worker through its own write chain: HDRA and n-step,
``collectors.buffer.StreamWriter``), makes the updates that keep ``pretrain.utd`` updates per env step,
and publishes the weights to the workers (``pretrain.utd=0``: collect only). Every ``checkpoint_every_steps`` (and at the end, or on
Ctrl-C) it writes the trainer checkpoint in the on-board format (``learner/checkpoint.pt``: what
``pipeline.train init_from=`` and ``pipeline.evaluate policy=`` load) and ``provenance.json``; an export writes a
uniform sample of the buffer beside the checkpoint (``<export>.prior.pt``: an on-board run's ``prior.data``). A resumed
run maps its buffer in place and goes on from the checkpoint, with new domains (the workers' seeds
move on with the env steps)."""
from __future__ import annotations

import dataclasses
import json
import logging
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDict

from collectors.buffer import StreamWriter, buffer_ready, make_replay_buffer, make_write_transforms, recover_buffer, save_prior
from collectors.parallel import close_parallel_collector, make_parallel_collector
from collectors.transforms import HDRA
from envs.tracks import BUILTIN_TRACKS
from losses.updater import SACUpdater
from pipeline.learner.checkpoint import CHECKPOINT_NAME, load_checkpoint, read_checkpoint, save_checkpoint
from pipeline.learner.config import LearnerConfig
from pipeline.learner.trainer import MetricsCSV, build_learner, make_sampler
from rl_env.domains import pool_of_config
from rl_env.factory import rl_config

log = logging.getLogger("pipeline.pretrain")
PROVENANCE = "provenance.json"


@dataclass
class Counters:
    """Env steps and updates so far (the checkpoint's ``counters``, as on board)."""

    env_steps: int = 0
    updates: int = 0

    def snapshot(self) -> dict[str, int]:
        return dataclasses.asdict(self)


def commit() -> str | None:
    """The source's git commit (with ``+dirty`` for uncommitted changes), None outside a checkout."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True).stdout
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True,
                               text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    return head.strip() + ("+dirty" if dirty.strip() else "")


def provenance(cfg: dict, tracks: list[dict], counters: Counters, wall_s: float, collector: str, done: bool,
               source: str | None) -> dict:
    """What made a pretrained checkpoint: command, commit (``source``, the code's when this run or resume started),
    config, tracks, ranges, env steps, wall time."""
    trained = [t["name"] for t in tracks]
    return {"command": " ".join(["python -m pipeline.pretrain", *sys.argv[1:]]), "commit": source, "config": cfg,
            "tracks": trained, "held_out": [t for t in BUILTIN_TRACKS if t not in trained],
            "width_scales": {t["name"]: t["width_scale"] for t in tracks if "width_scale" in t},  # a name alone is
            # the circuit at scale 1 (track=generated track.seed=... track.length=... track.width_scale=...)
            "randomise": cfg["pretrain"]["randomise"], "init_from": cfg.get("init_from"),
            "env_steps": counters.env_steps, "updates": counters.updates,
            "wall_s": wall_s, "workers": cfg["pretrain"]["workers"], "collector": collector, "finished": done,
            "written": time.time()}


def export(path: Path, checkpoint: Path, record: dict) -> None:
    """The final networks for others to start from: the checkpoint without its optimizer (``init_from`` and
    ``pipeline.evaluate`` start a fresh one), with ``<path without .pt>.provenance.json`` beside it."""
    state = read_checkpoint(checkpoint)
    state.pop("optimizer", None)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({**state, "provenance": record}, path)
    path.with_suffix(".provenance.json").write_text(json.dumps(record, indent=1, default=str))


def prior_path(export_path: Path) -> Path:
    """The prior-data file beside an exported checkpoint (``prior.data`` of an on-board run)."""
    return export_path.with_suffix(".prior.pt")


def pretrain(cfg: dict, run_dir: Path, resume: bool = False) -> dict:
    """Pretrain until ``pretrain.env_steps`` env steps or ``pretrain.max_wall_min`` of wall time (in all, over
    resumes); returns the provenance record."""
    p = cfg["pretrain"]
    source = commit()  # the code that runs: an edit of the checkout during the hour of pretraining is not it
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)  # as the on-board trainer: Adam's denormals (pipeline.learner.trainer)
    torch.manual_seed(cfg["seed"])
    lcfg = LearnerConfig.from_run_config(cfg, obs_dim=rl_config(cfg).obs_size)
    actor, loss, updater = build_learner(lcfg)
    learner_dir = run_dir / "learner"
    ckpt = learner_dir / CHECKPOINT_NAME
    rb = make_replay_buffer(lcfg.sac.buffer_size, learner_dir / "buffer", None, batch_size=lcfg.sac.batch_size,
                            existsok=resume)
    counters = Counters()
    if resume:
        counters = Counters(**load_checkpoint(ckpt, actor=actor, loss=loss, updater=updater)["counters"])
        kept, dropped = recover_buffer(rb, learner_dir / "buffer")
        log.info("resuming at %d env steps, %d updates; the buffer goes on with %d transitions (%d dropped)",
                 counters.env_steps, counters.updates, kept, dropped)
    elif cfg.get("init_from"):  # go on from a checkpoint (e.g. pretrained/map_turbo.pt) with this run's pool and car
        load_checkpoint(Path(cfg["init_from"]), actor=actor, loss=loss)
        log.info("starting from the networks and entropy coefficient of %s (a fresh optimizer and buffer)",
                 cfg["init_from"])
    acts_from_start = resume or bool(cfg.get("init_from"))  # no random-action warm-up for a policy that drives
    algo = lcfg.algo
    writer = StreamWriter(rb, lambda: make_write_transforms(
        HDRA(steps=algo.hdra_steps, penalty=cfg["rl"]["penalty"]) if algo.hdra else None,
        n_steps=algo.n_step, gamma=lcfg.sac.gamma))
    tracks = pool_of_config(p["tracks"])
    env_kwargs = [{"cfg": cfg, "tracks": tracks, "ranges": p["randomise"], "episode_s": p["episode_s"],
                   "seed": 7919 * cfg["seed"] + 104729 * i + counters.env_steps, "stream": i} for i in range(p["workers"])]
    warmup = max(lcfg.sac.warmup_frames, lcfg.sac.batch_size)
    left = max(p["env_steps"] - counters.env_steps, 0)  # a budget rounded up to whole batches of every worker
    batches = -(-left // (p["frames_per_batch"] * p["workers"])) * p["workers"]
    collector = make_parallel_collector(env_kwargs, actor, p["frames_per_batch"], batches * p["frames_per_batch"],
                                        init_random_frames=0 if acts_from_start else warmup, ray=p["ray"])
    kind = type(collector).__name__
    sample = make_sampler(rb, lcfg, counters.updates)
    metrics = MetricsCSV(learner_dir / "train_metrics.csv")
    wall_before = json.loads((run_dir / PROVENANCE).read_text())["wall_s"] if resume else 0.0
    t0 = time.monotonic()
    next_ckpt = counters.env_steps + p["checkpoint_every_steps"]
    next_log, window = t0 + 10.0, (t0, counters.env_steps, counters.updates)
    sample_s = update_s = 0.0
    done = False

    def record() -> dict:
        return provenance(cfg, tracks, counters, wall_before + time.monotonic() - t0, kind, done, source)

    def checkpoint() -> None:
        save_checkpoint(ckpt, actor, loss, updater, counters, lcfg.to_dict())
        (run_dir / PROVENANCE).write_text(json.dumps(record(), indent=1, default=str))

    log.info("pretraining on %d tracks with %d %s workers to %d env steps (UTD %g)", len(tracks), p["workers"], kind,
             p["env_steps"], p["utd"])
    try:
        for batch in collector:
            counters.env_steps += batch.numel()
            writer.extend(batch)
            if buffer_ready(rb, warmup):
                due = round(p["utd"] * counters.env_steps) - counters.updates
                for _ in range(max(due, 0)):
                    ta = time.perf_counter()
                    b = sample()
                    tb = time.perf_counter()
                    out = updater.step(b)
                    sample_s += tb - ta
                    update_s += time.perf_counter() - tb
                    counters.updates += 1
                collector.update_policy_weights_(TensorDict.from_module(actor).data)
            now = time.monotonic()
            if now >= next_log and counters.updates > window[2]:
                dt, steps, updates = now - window[0], counters.env_steps - window[1], counters.updates - window[2]
                vals = dataclasses.asdict(SACUpdater.metrics(out))
                vals.update(updates_per_s=updates / dt, sample_ms=1e3 * sample_s / updates, update_ms=1e3 * update_s / updates)
                metrics.row({"time": time.time(), "updates": counters.updates, "env_steps": counters.env_steps, **vals})
                log.info("env steps %d/%d (%.0f/s), updates %d (%.0f/s) | q %.3f pi %.3f alpha %.3f", counters.env_steps,
                         p["env_steps"], steps / dt, counters.updates, updates / dt, vals["loss_qvalue"],
                         vals["loss_actor"], vals["alpha"])
                next_log, window, sample_s, update_s = now + 10.0, (now, counters.env_steps, counters.updates), 0.0, 0.0
            if counters.env_steps >= next_ckpt:
                checkpoint()
                next_ckpt = counters.env_steps + p["checkpoint_every_steps"]
            wall_min = (wall_before + time.monotonic() - t0) / 60.0
            if counters.env_steps >= p["env_steps"] or (p["max_wall_min"] is not None and wall_min >= p["max_wall_min"]):
                done = True
                break
        else:
            if counters.env_steps < p["env_steps"]:  # no silent success: the workers stopped delivering
                raise RuntimeError(f"the {kind} stopped after {counters.env_steps} of {p['env_steps']} env steps")
            done = True
    finally:
        close_parallel_collector(collector)  # a worker that failed must not keep this process alive
        metrics.close()
        checkpoint()  # also on Ctrl-C or an error: resume=<run dir> goes on from here
    final = record()
    if p["export"]:
        export(Path(p["export"]), ckpt, final)
        if p["export_prior"]:
            prior = prior_path(Path(p["export"]))
            rows = save_prior(rb, prior, p["export_prior"], final, seed=cfg["seed"])
            log.info("prior data: %d of the buffer's %d transitions in %s", rows, len(rb), prior)
    return final
