"""One training run from its plain config: its steps (a battery of training, the deployment
protocol for the trained policy and for a classical controller) and :func:`run`, which drives
them after the plan of ``pipeline.runs.stages`` and records each in the run's ``summary.json``.
``pipeline.train`` is the Hydra entry point around it."""
from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from collectors.buffer import make_write_transforms
from collectors.run_lock import RunDirLock
from collectors.transforms import HDRA
from envs.world import ConfigError
from losses.networks import make_actor_critic
from pipeline.learner.checkpoint import load_checkpoint, previous
from pipeline.learner.config import LearnerConfig
from pipeline.learner.orchestrator import run_async
from pipeline.learner.single_process import run_sync
from pipeline.runs import stages
from pipeline.runs.config import baseline_config, deployment_safety, on_track, policy_name, safety_modes
from pipeline.runs.directory import FAILURE, SUMMARY, read_events, read_json, write_json
from pipeline.runs.figures import LapProfile
from pipeline.runs.progress import TrainingMonitor
from pipeline.runs.protocol import deploy_policy, deterministic_policy, run_protocol, write_run
from pipeline.runs.snapshots import PolicySnapshots, snapshot_dir, snapshot_path
from rl_env.factory import group_config, make_rl_env, make_world, rl_config, safety_mode

log = logging.getLogger("pipeline.train")  # the run's log lines keep the entry point's name


def is_interrupted(summary: dict) -> bool:
    """A run that stopped before its plan was done: killed (status still "running"), failed, or
    marked "interrupted" at an earlier resume."""
    return summary.get("status") in ("running", "interrupted") and bool(summary.get("pending"))


_LOCK: RunDirLock | None = None  # this process's lock of its run directory, held until it exits


RUN_IDENTITY = ("controller", "mode", "env", "track", "tires", "seed")  # what a resumed run cannot change


def check_resume(cfg: DictConfig, saved: DictConfig, run_dir: Path, overrides: list[str]) -> None:
    """A resume goes on with the run's own config: a command-line choice of another controller, mode,
    car, track, tires or seed is refused (one line), as are a bad ``minutes`` or ``batteries``."""
    for override in overrides:
        key, _, value = override.lstrip("+~").partition("=")
        group = key.split(".")[0]
        if group in RUN_IDENTITY:
            mine = OmegaConf.select(saved, key if "." in key or group == "seed" else f"{key}.name")
            mine = saved.rl.mode if group == "mode" else mine
            if str(mine) != value:
                raise ConfigError(f"resume: {run_dir} is a run with {group}={mine}; {override} does not match "
                                  "(a resumed run keeps its own config; start a new run for another one)")
    if not cfg.minutes > 0:
        raise ConfigError(f"minutes={cfg.minutes}: must be > 0 (minutes of driving per battery)")
    if not (isinstance(cfg.batteries, int) and cfg.batteries >= 1):
        raise ConfigError(f"batteries={cfg.batteries}: must be an integer >= 1")


def open_run(cfg: DictConfig, output_dir: Path, overrides: list[str] = ()) -> tuple[Path, DictConfig, dict]:
    """The run directory (locked for this process: one run per directory), its config and its summary
    so far: a fresh one, or the run to resume. An interrupted run (killed, failed) goes on with its own
    config and the stages it had left, its interrupted battery for the driving time that battery had
    left; a finished run gets ``batteries`` more batteries of ``minutes`` from the command line (its
    latest deployment moves from ``deploy/`` to its own directory, as the new one takes ``deploy/``).
    ``overrides``: the command line's (a resume refuses ones that change what the run is)."""
    global _LOCK
    if not cfg.resume:
        _LOCK = RunDirLock(output_dir).acquire()
        OmegaConf.save(cfg, output_dir / "config.yaml")
        return output_dir, cfg, {}
    run_dir = Path(cfg.resume).absolute()
    if not (run_dir / "config.yaml").is_file():
        raise ValueError(f"resume: {run_dir} is not a training run directory (no config.yaml)")
    saved = OmegaConf.load(run_dir / "config.yaml")
    check_resume(cfg, saved, run_dir, overrides)
    _LOCK = RunDirLock(run_dir).acquire()
    if "sac" in saved and "critic_warmup_updates" not in saved.sac:
        saved.sac.critic_warmup_updates = 0  # what runs from before the key did
    summary = read_json(run_dir / SUMMARY) or {}
    if is_interrupted(summary):
        return run_dir, saved, summary
    saved.minutes, saved.batteries = cfg.minutes, cfg.batteries
    saved.transfer_track = None  # a resumed run goes on on the track it is on
    saved.references = saved.get("references", [])
    latest = next((d for d in summary.get("deployments", []) if d["dir"] == "deploy"), None)
    if latest is not None and (run_dir / "deploy").is_dir():  # the new last deployment takes deploy/
        latest["dir"] = stages.deploy_dir(latest["label"])
        (run_dir / "deploy").rename(run_dir / latest["dir"])
    summary.pop("pending", None)
    return run_dir, saved, summary


def learner_config(cfg: dict) -> LearnerConfig:
    """The learning side of a plain train config, with the observation size of its environment."""
    return LearnerConfig.from_run_config(cfg, obs_dim=rl_config(cfg).obs_size)


def driven_s(run_dir: Path) -> float:
    """Driving time of the run so far (all batteries), from its curricula."""
    curricula = run_dir / "curricula.json"
    return json.loads(curricula.read_text())["driven_s"] if curricula.is_file() else 0.0


def train_battery(cfg: dict, run_dir: Path, budget_s: float) -> dict:
    """Drive (and learn) until the run has driven ``budget_s`` in all; the learner continues from the
    run's checkpoint and replay buffer where there are any (a later battery, or an interrupted one).
    Returns the learner's summary with the battery's driving time and wall time."""
    before = driven_s(run_dir)
    resume = (run_dir / "learner" / "buffer").is_dir()
    if resume and not cfg["algo"]["async"]:
        raise ValueError("algo.async=false (the synchronous ablation) cannot resume: drive it as one battery "
                         "(minutes=<all of it>, batteries=1)")
    algo = cfg["algo"]
    hdra = HDRA(steps=algo["hdra_steps"], penalty=cfg["rl"]["penalty"]) if algo["hdra"] else None
    writes = make_write_transforms(hdra, n_steps=algo["n_step"], gamma=cfg["sac"]["gamma"])
    env_kwargs = {"cfg": cfg, "seed": cfg["seed"], "run_dir": str(run_dir), "budget_s": budget_s}
    learner_dir = run_dir / "learner"
    ckpt = learner_dir / "checkpoint.pt"
    from collectors.env_factory import make_env

    t0 = time.time()
    snapshots = PolicySnapshots(run_dir, cfg["deploy_at_min"], before, budget_s)
    monitor = TrainingMonitor(run_dir, budget_s, before, logger=cfg["logger"], snapshots=snapshots)
    try:
        if algo["async"]:
            train = run_async(make_env, learner_dir, cfg=learner_config(cfg), env_kwargs=env_kwargs,
                              write_transforms=writes, resume_from=ckpt if ckpt.is_file() or previous(ckpt).is_file() else None,
                              resume_buffer=resume, lock_dir=run_dir, on_tick=monitor,
                              init_from=Path(cfg["init_from"]) if cfg.get("init_from") else None)
        else:
            train = run_sync(make_env, learner_dir, cfg=learner_config(cfg), env_kwargs=env_kwargs,
                             write_transforms=writes)
    finally:
        monitor.close()
    return {**train, "driven_before_s": before, "driven_after_s": driven_s(run_dir), "wall_start": t0,
            "wall_end": time.time()}


def stage_record(stage: stages.Battery | stages.Deployment) -> dict:
    return {"kind": "battery" if isinstance(stage, stages.Battery) else "deployment", **dataclasses.asdict(stage)}


def stage_of(record: dict) -> stages.Battery | stages.Deployment:
    fields = {k: v for k, v in record.items() if k != "kind"}
    return stages.Battery(**fields) if record["kind"] == "battery" else stages.Deployment(**fields)


def deploy_controller(cfg: dict, ctrl_cfg: dict, out: Path) -> dict:
    """A classical controller through the protocol on the config's track, on a fresh car."""
    world = make_world(cfg, seed=cfg["seed"] + 1000, controller=ctrl_cfg)
    d = cfg["deploy_cfg"]
    trace, metrics = run_protocol(world.car, world.controller, world.track, d["clean_laps"], d["max_laps"], d["max_time"])
    return write_run(out, trace, metrics, world.track, ctrl_cfg["name"].upper(),
                     extra={"controller": ctrl_cfg["name"], "track": world.track.name})


def deploy_trained(cfg: dict, run_dir: Path, checkpoint: Path, reference: LapProfile | None,
                   out: Path | None = None) -> dict:
    """The trained policy through the protocol on the config's track: deterministic actions at
    15 Hz, fresh car, the curricula frozen at the checkpoint's (a snapshot's own, else the run's
    latest); written to ``out`` (default ``run_dir/deploy``)."""
    from rl_env.env import Curricula

    d = cfg["deploy_cfg"]
    deploy_cfg = {**deployment_safety(cfg), "rl": {**cfg["rl"], "rl_rate_hz": d["rl_rate_hz"]}}
    actor, _ = make_actor_critic(rl_config(cfg).obs_size, 2, tuple(cfg["sac"]["hidden"]), cfg["sac"]["activation"])
    state = load_checkpoint(checkpoint, actor=actor)
    curricula = run_dir / "curricula.json"
    curricula = (Curricula(**state["curricula"]) if state.get("curricula")
                 else Curricula.load(curricula) if curricula.is_file() else None)
    env = make_rl_env(deploy_cfg, seed=cfg["seed"] + 2000, curricula=curricula, frozen=True)
    trace, metrics = deploy_policy(env, deterministic_policy(actor), d["clean_laps"], d["max_laps"], d["max_time"])
    return write_run(out or run_dir / "deploy", trace, metrics, env.track, policy_name(cfg), reference,
                     extra={"safety": safety_mode(deploy_cfg)})


def count_events(run_dir: Path) -> dict:
    """Training violations and safety-filter interventions in the run's events.csv so far."""
    events = [e["event"] for e in read_events(run_dir / "events.csv")]
    return {"violations": events.count("violation"), "interventions": events.count("safety")}


def baseline_runs(cfg: dict, run_dir: Path, track: str, summary: dict) -> dict:
    """The base controller and the reference controllers on ``track`` (each deployed once per run):
    ``baseline/`` for the base on the run's own track, ``baseline_<controller>_<track>/`` otherwise."""
    base = baseline_config(cfg)
    done = {(b["controller"], b["track"]): b for b in summary.setdefault("baselines", [])}
    out = {}
    for ctrl in [base, *(group_config("controller", name) for name in cfg["references"])]:
        name = ctrl["name"]
        sub = "baseline" if ctrl is base and track == cfg["track"]["name"] else f"baseline_{name}_{track}"
        if (name, track) not in done:
            saved = read_json(run_dir / sub / SUMMARY)  # deployed by an earlier call of this run
            done[(name, track)] = {**(saved or deploy_controller(on_track(cfg, track), ctrl, run_dir / sub)),
                                   "controller": name, "track": track, "dir": sub}
            summary["baselines"].append(done[(name, track)])
        out[name] = done[(name, track)]
    return out


BATTERY_KEYS = ("driven_before_s", "driven_after_s", "wall_start", "wall_end", "env_steps", "updates", "updates_per_s",
                "env_steps_per_s", "utd", "trainer_died")


def drive_battery(cfg: dict, run_dir: Path, stage: stages.Battery, summary: dict) -> None:
    """Train one battery and record it, with the run's training totals so far. The battery's budget is
    recorded first (``battery_in_progress``): an interrupted battery goes on to the same budget."""
    current = summary.get("battery_in_progress")
    if current is None or current["number"] != stage.number:
        before = driven_s(run_dir)
        current = {"number": stage.number, "track": stage.track, "driven_before_s": before,
                   "budget_s": before + 60.0 * cfg["minutes"], "events_before": count_events(run_dir)}
        summary["battery_in_progress"] = current
        write_json(run_dir / SUMMARY, summary)
    log.info("battery %d on %s: %.1f of %.1f min driven", stage.number, stage.track,
             (driven_s(run_dir) - current["driven_before_s"]) / 60.0,
             (current["budget_s"] - current["driven_before_s"]) / 60.0)
    train = train_battery(on_track(cfg, stage.track), run_dir, current["budget_s"])
    train["driven_before_s"] = current["driven_before_s"]
    del summary["battery_in_progress"]
    after, before = count_events(run_dir), current.get("events_before", {})
    summary["batteries"].append({"number": stage.number, "track": stage.track, **{k: train.get(k) for k in BATTERY_KEYS},
                                 **{k: v - before.get(k, 0) for k, v in after.items()}})
    summary["train"] = {"minutes_driven": train["driven_after_s"] / 60.0, "env_steps": train["env_steps"],
                        "updates": train["updates"], "wall_s": summary.get("train", {}).get("wall_s", 0.0),
                        **{k: train.get(k) for k in ("updates_per_s", "env_steps_per_s", "utd")},
                        "trainer_died": any(b.get("trainer_died") for b in summary["batteries"])}


def deploy_stage(cfg: dict, run_dir: Path, stage: stages.Deployment, summary: dict) -> None:
    """Deploy the policy (and, once per track, the baselines) and record it; T is the training on that track."""
    log.info("deployment %s on %s", stage.label, stage.track)
    base = baseline_config(cfg)["name"]
    bases = baseline_runs(cfg, run_dir, stage.track, summary) if cfg["baseline"] else {}
    best = run_dir / bases[base]["dir"] / "best_lap.npz" if bases else None
    reference = LapProfile.load(best) if best is not None and best.is_file() else None
    driven = sum(b["driven_after_s"] - b["driven_before_s"] for b in summary["batteries"] if b["track"] == stage.track)
    deploy_snapshots(cfg, run_dir, stage.track, reference, summary)
    metrics = deploy_trained(on_track(cfg, stage.track), run_dir, run_dir / "learner" / "checkpoint.pt",
                             reference, run_dir / stage.dir)
    summary["deployments"].append({"label": stage.label, "track": stage.track, "dir": stage.dir, **metrics,
                                   "T_min": driven / 60.0})
    summary["policy"] = summary["deployments"][-1]
    if bases:
        summary["baseline"] = bases[base]


def deploy_snapshots(cfg: dict, run_dir: Path, track: str, reference: LapProfile | None, summary: dict) -> None:
    """The policies kept at ``deploy_at_min`` (``pipeline.runs.snapshots``) not deployed yet, each through
    the protocol into ``deploy_<m>min/``, recorded in ``summary["snapshots"]`` one by one (a resume skips them)."""
    done = {s["minutes"] for s in summary.setdefault("snapshots", [])}
    for minutes in sorted(set(cfg["deploy_at_min"]) - done):
        path = snapshot_path(run_dir, minutes)
        if not path.is_file():  # beyond the run's driving, or before a resumed run's battery
            continue
        kept = {k: v for k, v in load_checkpoint(path).items() if k in ("driven_s", "env_steps", "updates")}
        log.info("deployment of the policy at %g min of driving on %s", minutes, track)
        metrics = deploy_trained(on_track(cfg, track), run_dir, path, reference, run_dir / snapshot_dir(minutes))
        summary["snapshots"].append({"minutes": minutes, "track": track, "dir": snapshot_dir(minutes), **kept, **metrics})
        write_json(run_dir / SUMMARY, summary)


def run(cfg: DictConfig, run_dir: Path, summary: dict) -> dict:
    """Drive the run's batteries and deployments (``pipeline.runs.stages.plan``), recording each in
    summary.json, with the stages still to come (``pending``): an interrupted run goes on with those."""
    plain = OmegaConf.to_container(cfg, resolve=True)
    t0 = time.time()
    wall_before = summary.get("train", {}).get("wall_s", 0.0)
    interrupted = is_interrupted(summary)
    summary.update({"controller": plain["controller"]["name"], "track": plain["track"]["name"],
                    "tires": plain["tires"]["name"], "seed": plain["seed"],
                    "mode": rl_config(plain).mode, "safety": safety_modes(plain), "started": summary.get("started", t0)})
    summary.setdefault("batteries", [])
    summary.setdefault("deployments", [])
    (run_dir / FAILURE).unlink(missing_ok=True)  # a resumed run's earlier failure is history now
    if interrupted:
        pending = [stage_of(r) for r in summary["pending"]]
        note = {"resumed": time.time(), "stage": summary["pending"][0]}
        current = summary.get("battery_in_progress")
        if current is not None:
            note["battery_driven_min"] = (driven_s(run_dir) - current["driven_before_s"]) / 60.0
            note["battery_min"] = (current["budget_s"] - current["driven_before_s"]) / 60.0
        summary.setdefault("interruptions", []).append(note)
        summary["status"] = "interrupted"
        write_json(run_dir / SUMMARY, summary)
        log.warning("resuming an interrupted run at %s%s", _describe(pending[0]),
                    f" ({note['battery_driven_min']:.1f} of {note['battery_min']:.1f} min driven)"
                    if current is not None else "")
    else:
        history = tuple(b["track"] for b in summary["batteries"])
        if not history and (run_dir / "learner" / "checkpoint.pt").is_file():  # from before batteries were recorded
            history = (plain["track"]["name"],)
        if plain["transfer_track"] is not None:
            group_config("track", plain["transfer_track"])  # an unknown track fails now, not after a battery
        pending = stages.plan(plain["track"]["name"], plain["batteries"], plain["transfer_track"], plain["deploy"],
                              history)
    summary["status"] = "running"
    summary["pending"] = [stage_record(st) for st in pending]
    write_json(run_dir / SUMMARY, summary)
    if plain["baseline"]:
        bases = baseline_runs(plain, run_dir, plain["track"]["name"], summary)
        summary["baseline"] = bases[baseline_config(plain)["name"]]
    write_json(run_dir / SUMMARY, summary)
    try:
        while pending:
            stage = pending[0]
            if isinstance(stage, stages.Battery):
                drive_battery(plain, run_dir, stage, summary)
            else:
                deploy_stage(plain, run_dir, stage, summary)
            pending.pop(0)
            summary["pending"] = [stage_record(st) for st in pending]
            summary.setdefault("train", {})["wall_s"] = wall_before + time.time() - t0
            write_json(run_dir / SUMMARY, summary)
    except KeyboardInterrupt:  # Ctrl-C, SIGTERM on the car: resume=<run dir> goes on from here
        summary["status"] = "interrupted"
        write_json(run_dir / SUMMARY, summary)
        raise
    summary.update({"status": "done", "finished": time.time()})
    write_json(run_dir / SUMMARY, summary)
    return summary


def _describe(stage: stages.Battery | stages.Deployment) -> str:
    if isinstance(stage, stages.Battery):
        return f"battery {stage.number} on {stage.track}"
    return f"the deployment {stage.label} on {stage.track}"
