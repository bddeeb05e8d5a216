"""Checks of a plain (resolved) train config before anything is built, spawned or written.

    validate_train_config(OmegaConf.to_container(cfg, resolve=True))   # pipeline.train, a fresh run

Every problem is one line naming the key, the bad value and what is allowed
(``minutes=-1: must be > 0 (minutes of driving per battery)``), raised as :class:`ConfigError`;
then the world is built once (tires, track, vehicle, controllers; no car, no process, no file), so
that a bad track, raceline, tire or vehicle file fails here with its own named error
(``TrackFileError``, ``ValueError``).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Callable, Mapping

from envs.sim import LidarConfig, SimEffects
from envs.tracks import BUILTIN_TRACKS
from envs.tracks.generate import CORNERS, LENGTHS, WIDTH_SCALES
from envs.world import ConfigError, from_mapping, make_tires, make_track, make_vehicle
from losses.config import ACTIVATIONS, UPDATE_MODES, SACConfig, cxx_compiler
from pipeline.learner.checkpoint import check_networks
from pipeline.learner.config import AlgoConfig, LearnerConfig
from rl_env.domains import LENGTH_SPREADS, DomainRanges, corner_rules
from rl_env.factory import (
    E2E_CONTROLLER,
    check_filterable,
    check_residual_base,
    config_options,
    make_controller,
    make_recovery,
    rl_config,
    safety_config,
    safety_mode,
)
from rl_env.safety import SAFETY_MODES

MISSING = "???"  # OmegaConf's mandatory value, left as this string by to_container(resolve=True)
LOGGERS = ("csv", "tensorboard")
DEPLOY_KEYS = ("rl_rate_hz", "safety", "clean_laps", "max_laps", "max_time")


def show(v: Any) -> str:
    """A value as it is written on the command line."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(show(x) for x in v) + "]"
    return str(v) if not isinstance(v, str) or v else "''"


def get(cfg: Mapping, key: str) -> Any:
    node: Any = cfg
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ConfigError(f"{key}: missing from the config")
        node = node[part]
    return node


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def bad(key: str, v: Any, rule: str) -> ConfigError:
    return ConfigError(f"{key}={show(v)}: {rule}")


def number(cfg: Mapping, key: str, ok: Callable[[float], bool], rule: str, integer: bool = False,
           optional: bool = False) -> Any:
    """The value of ``key``: a (finite) number, an integer with ``integer``, or null with ``optional``;
    ``ok(value)`` must hold, else the error says ``rule``."""
    v = get(cfg, key)
    if v is None and optional:
        return v
    if integer and not is_int(v):
        raise bad(key, v, f"must be an integer {rule}")
    if not is_number(v) or not math.isfinite(v):
        raise bad(key, v, f"must be a finite number {rule}")
    if not ok(v):
        raise bad(key, v, f"must be {rule}")
    return v


def flag(cfg: Mapping, key: str) -> None:
    v = get(cfg, key)
    if not isinstance(v, bool):
        raise bad(key, v, "must be true or false")


def pair(cfg: Mapping, key: str, ordered: str) -> None:
    """A [low, high] list of two finite numbers, low <= high."""
    v = get(cfg, key)
    if not isinstance(v, (list, tuple)) or len(v) != 2 or not all(is_number(x) and math.isfinite(x) for x in v):
        raise bad(key, v, f"must be a list of 2 numbers [{ordered}]")
    if v[0] > v[1]:
        raise bad(key, v, f"must be ordered [{ordered}] with the first <= the second")


def choice(cfg: Mapping, key: str, allowed: tuple, what: str = "") -> Any:
    v = get(cfg, key)
    if v not in allowed:
        raise bad(key, v, f"must be one of {', '.join(show(a) for a in allowed)}{what}")
    return v


def missing_values(node: Any, prefix: str = "") -> list[str]:
    """Keys holding OmegaConf's mandatory ``???`` (e.g. ``track.centerline`` of ``track=custom``)."""
    if isinstance(node, Mapping):
        return [k for key, v in node.items() for k in missing_values(v, f"{prefix}{key}.")]
    if isinstance(node, list):
        return [k for i, v in enumerate(node) for k in missing_values(v, f"{prefix}{i}.")]
    return [prefix[:-1]] if node == MISSING else []


def check_run(cfg: Mapping) -> None:
    number(cfg, "seed", lambda v: v >= 0, ">= 0 (the run's random seed)", integer=True)
    number(cfg, "minutes", lambda v: v > 0, "> 0 (minutes of driving per battery)")
    number(cfg, "batteries", lambda v: v >= 1, ">= 1 (batteries of `minutes` each)", integer=True)
    number(cfg, "checkpoint_every_min", lambda v: v > 0, "> 0 (minutes of driving between checkpoints)")
    at = get(cfg, "deploy_at_min")
    if not isinstance(at, list) or not all(is_number(m) and math.isfinite(m) and m > 0 for m in at):
        raise bad("deploy_at_min", at, "must be a list of minutes of driving > 0 (e.g. [5, 10]), or []")
    for key in ("realtime", "deploy", "baseline"):
        flag(cfg, key)
    choice(cfg, "logger", LOGGERS)
    transfer = get(cfg, "transfer_track")
    if transfer is not None and transfer not in BUILTIN_TRACKS:
        raise bad("transfer_track", transfer, f"must be a built-in track ({', '.join(BUILTIN_TRACKS)}) or null")
    refs = get(cfg, "references")
    controllers = tuple(c for c in config_options("controller") if c != E2E_CONTROLLER)
    if not isinstance(refs, list) or any(r not in controllers for r in refs):
        raise bad("references", refs, f"must be a list of built-in controllers ({', '.join(controllers)})")


def check_init_from(cfg: Mapping) -> None:
    """``init_from``: null, or a readable checkpoint whose networks fit this run (one line otherwise)."""
    path = get(cfg, "init_from")
    if path is None:
        return
    if not isinstance(path, str) or not Path(path).is_file():
        raise bad("init_from", path, "must be null or a trainer checkpoint file (e.g. <run>/learner/checkpoint.pt)")
    if not get(cfg, "algo")["async"]:
        raise bad("init_from", path, "works with algo.async=true (the synchronous ablation starts from scratch)")
    check_networks(Path(path), LearnerConfig.from_run_config(cfg, obs_dim=rl_config(cfg).obs_size).to_dict())


def check_prior(cfg: Mapping) -> None:
    """``prior``: no data, or a prior-data file whose observations fit this run, a share in [0, 1], an update count."""
    number(cfg, "prior.fraction", lambda v: 0 <= v <= 1, "in [0, 1] (share of each batch from prior.data)")
    number(cfg, "prior.updates", lambda v: v >= 0, ">= 0 (the update at which the share has fallen to none)",
           integer=True)
    path = get(cfg, "prior.data")
    if path is None:
        return
    if not isinstance(path, str) or not Path(path).is_file():
        raise bad("prior.data", path, "must be null or a prior-data file of pipeline.pretrain (<pretrain.export "
                                      "without .pt>.prior.pt)")
    if get(cfg, "sac.update") != "fast_bf16":
        raise bad("prior.data", path, "works with sac.update=fast_bf16 (the batches of sac.update=torchrl are "
                                      "TorchRL's own samples)")
    from collectors.buffer import PriorError, load_prior  # torchrl: imported only for a run that names prior data

    try:
        load_prior(path, rl_config(cfg).obs_size)
    except PriorError as e:
        raise bad("prior.data", path, str(e).removeprefix(f"{path}: ")) from None


def check_rl(cfg: Mapping) -> None:
    for key, rule in (("rl_rate_hz", "env steps per second of driving"), ("control_rate_hz", "controller ticks per second"),
                      ("horizon", "m of raceline in the observation"), ("e2e_alpha_step", "speed curriculum step"),
                      ("recovery_speed_max", "m/s"), ("max_recovery_time", "s"), ("recovery_brake_step", "m/s")):
        number(cfg, f"rl.{key}", lambda v: v > 0, f"> 0 ({rule})")
    number(cfg, "rl.n_points", lambda v: v >= 1, ">= 1 (raceline points in the observation)", integer=True)
    number(cfg, "rl.e2e_clean_laps", lambda v: v >= 1, ">= 1 (clean laps per curriculum step)", integer=True)
    for key in ("steer_residual", "e2e_steer", "e2e_speed_min", "penalty", "progress_gain", "psi_filter_step",
                "realign_heading", "realign_offset", "recovery_yaw_gain"):
        number(cfg, f"rl.{key}", lambda v: v >= 0, ">= 0")
    pair(cfg, "rl.speed_residual", "min, max m/s")
    pair(cfg, "rl.e2e_alpha", "start, end")
    pair(cfg, "rl.psi_filter", "start, end rad")
    rl_config(cfg)  # unknown or missing keys of rl, its mode


def check_sac(cfg: Mapping) -> None:
    SACConfig.from_mapping(get(cfg, "sac"))  # unknown or missing keys
    number(cfg, "sac.lr", lambda v: v > 0, "> 0 (learning rate)")
    number(cfg, "sac.gamma", lambda v: 0 < v < 1, "in (0, 1) (discount)")
    batch = number(cfg, "sac.batch_size", lambda v: v >= 1, ">= 1", integer=True)
    number(cfg, "sac.buffer_size", lambda v: v >= batch, f">= sac.batch_size ({batch})", integer=True)
    number(cfg, "sac.tau", lambda v: 0 < v <= 1, "in (0, 1] (target network soft update)")
    number(cfg, "sac.alpha_init", lambda v: v > 0, "> 0 (initial entropy coefficient)")
    number(cfg, "sac.warmup_frames", lambda v: v >= 1, ">= 1 (frames in the buffer before the first update)",
           integer=True)
    number(cfg, "sac.critic_warmup_updates", lambda v: v >= 0, ">= 0 (updates that train the critics only)",
           integer=True)
    hidden = get(cfg, "sac.hidden")
    if not isinstance(hidden, list) or not hidden or not all(is_int(h) and h >= 1 for h in hidden):
        raise bad("sac.hidden", hidden, "must be a non-empty list of layer sizes >= 1, e.g. [256, 256]")
    entropy = get(cfg, "sac.target_entropy")
    if entropy != "auto" and not (is_number(entropy) and math.isfinite(entropy)):
        raise bad("sac.target_entropy", entropy, "must be auto or a number")
    choice(cfg, "sac.activation", ACTIVATIONS)
    choice(cfg, "sac.update", UPDATE_MODES)
    flag(cfg, "sac.compile")
    if get(cfg, "sac.compile") and get(cfg, "sac.update") == "fast_bf16" and cxx_compiler() is None:
        raise bad("sac.compile", True, "needs a C++ compiler for torch.compile (g++ on PATH, or $CXX); "
                                       "install one or set sac.compile=false")


def check_algo(cfg: Mapping) -> None:
    AlgoConfig.from_mapping(get(cfg, "algo"))  # unknown or missing keys
    flag(cfg, "algo.async")
    flag(cfg, "algo.hdra")
    number(cfg, "algo.n_step", lambda v: v >= 1, ">= 1 (multi-step TD, 1 = plain TD)", integer=True)
    number(cfg, "algo.hdra_steps", lambda v: v >= 1, ">= 1 (HDRA's N)", integer=True)
    number(cfg, "algo.utd", lambda v: v > 0, "> 0 (updates per env step)")
    number(cfg, "algo.sync_every_steps", lambda v: v >= 1, ">= 1 (env steps between weight syncs)", integer=True)
    number(cfg, "algo.sync_period_s", lambda v: v > 0, "> 0 (s between weight syncs)")
    number(cfg, "algo.update_rate_hz", lambda v: v > 0, "> 0 or null (updates per second on the wall clock)",
           optional=True)
    number(cfg, "algo.max_lead_steps", lambda v: v > 0, "> 0 (env steps acting may run ahead)")


def check_deploy(cfg: Mapping) -> None:
    node = get(cfg, "deploy_cfg")
    unknown, missing = set(node) - set(DEPLOY_KEYS), set(DEPLOY_KEYS) - set(node)
    if unknown or missing:
        raise ConfigError(f"deploy_cfg: unknown key(s) {', '.join(sorted(unknown)) or '-'}; "
                          f"missing key(s) {', '.join(sorted(missing)) or '-'}")
    number(cfg, "deploy_cfg.rl_rate_hz", lambda v: v > 0, "> 0 (policy steps per second when deployed)")
    clean = number(cfg, "deploy_cfg.clean_laps", lambda v: v >= 1, ">= 1 (clean laps to finish)", integer=True)
    number(cfg, "deploy_cfg.max_laps", lambda v: v >= clean, f">= deploy_cfg.clean_laps ({clean})", integer=True)
    number(cfg, "deploy_cfg.max_time", lambda v: v > 0, "> 0 (s)")
    if node["safety"] is not None and node["safety"] not in SAFETY_MODES:
        raise bad("deploy_cfg.safety", node["safety"], f"must be null (as in training) or one of {', '.join(SAFETY_MODES)}")


def check_world(cfg: Mapping) -> None:
    """Build tires, track, vehicle and the controllers once: files fail here with their own error."""
    choice(cfg, "env.name", ("sim", "ros"))
    number(cfg, "track.raceline_margin", lambda v: v >= 0, ">= 0 (m from the boundaries)")
    number(cfg, "track.planning_margin", lambda v: 0 < v <= 1, "in (0, 1] (fraction of the grip limit)")
    env = get(cfg, "env")
    if env["name"] == "sim":
        number(cfg, "env.dt", lambda v: 0 < v <= 0.05, "in (0, 0.05] (s, physics step)")
        from_mapping(SimEffects, env.get("effects") or {}, "env.effects")
        if env.get("lidar") is not None:
            from_mapping(LidarConfig, env["lidar"], "env.lidar")
    tires = make_tires(get(cfg, "tires"))
    track = make_track(get(cfg, "track"), tires)
    vehicle = make_vehicle(env)
    ctrl = get(cfg, "controller")
    check_residual_base(cfg)
    base = None
    if ctrl.get("name") not in (E2E_CONTROLLER, "mpc"):  # MPC: CasADi would build its solver, seconds; none: E2E
        base = make_controller(ctrl, track, vehicle, tires)
    recovery = make_recovery(cfg, base, track, vehicle, tires)
    modes = {safety_mode(cfg), get(cfg, "deploy_cfg")["safety"]}
    if "model" in modes:
        if safety_mode(cfg) == "model":
            safety_config(cfg)
        check_filterable(base, recovery)


def validate_train_config(cfg: dict) -> None:
    """Raise :class:`ConfigError` (or the named error of a bad file) for a train config that cannot run;
    builds nothing that spawns a process or writes a file."""
    if not isinstance(cfg, Mapping):
        raise ConfigError(f"the train config must be a mapping, got {type(cfg).__name__}")
    holes = missing_values(cfg)
    if holes:
        raise ConfigError(f"{holes[0]}=???: a value is required (e.g. {holes[0]}=<value> on the command line)")
    check_run(cfg)
    check_rl(cfg)
    check_sac(cfg)
    check_algo(cfg)
    check_deploy(cfg)
    check_init_from(cfg)
    check_prior(cfg)
    check_world(cfg)


def check_pretrain(cfg: Mapping) -> None:
    """``pretrain``: counts, the track pool and the randomisation ranges (one line each)."""
    for key, rule in (("env_steps", "env steps in all"), ("workers", "collector processes"),
                      ("frames_per_batch", "frames per worker batch"), ("checkpoint_every_steps", "env steps")):
        number(cfg, f"pretrain.{key}", lambda v: v >= 1, f">= 1 ({rule})", integer=True)
    number(cfg, "pretrain.utd", lambda v: v >= 0, ">= 0 (updates per env step; 0: collect only, e.g. the prior data "
                                                   "of a checkpoint: pretrain.export_prior with init_from)")
    number(cfg, "pretrain.export_prior", lambda v: v >= 0, ">= 0 (transitions in the prior-data file; 0: none)",
           integer=True)
    number(cfg, "pretrain.max_wall_min", lambda v: v > 0, "> 0 (minutes of wall time) or null", optional=True)
    number(cfg, "pretrain.episode_s", lambda v: v > 0, "> 0 (s of driving per episode)")
    number(cfg, "pretrain.tracks.generated", lambda v: v >= 0, ">= 0 (generated circuits)", integer=True)
    number(cfg, "pretrain.tracks.seed", lambda v: v >= 0, ">= 0", integer=True)
    pair(cfg, "pretrain.tracks.lengths", "min, max m")
    lo, hi = get(cfg, "pretrain.tracks.lengths")
    if not LENGTHS[0] <= lo <= hi <= LENGTHS[1]:
        raise bad("pretrain.tracks.lengths", [lo, hi], f"must be within [{LENGTHS[0]:g}, {LENGTHS[1]:g}] m")
    if get(cfg, "pretrain.tracks.spread") not in LENGTH_SPREADS:
        raise bad("pretrain.tracks.spread", get(cfg, "pretrain.tracks.spread"), f"must be one of {', '.join(LENGTH_SPREADS)}")
    pair(cfg, "pretrain.tracks.width_scale", "min, max factor")
    lo, hi = get(cfg, "pretrain.tracks.width_scale")
    if not WIDTH_SCALES[0] <= lo <= hi <= WIDTH_SCALES[1]:
        raise bad("pretrain.tracks.width_scale", [lo, hi],
                  f"must be within [{WIDTH_SCALES[0]:g}, {WIDTH_SCALES[1]:g}] (factors on the generated widths)")
    corners = get(cfg, "pretrain.tracks.corners")
    rules = corner_rules(corners)
    if not rules or any(not isinstance(r, str) or r not in CORNERS for r in rules) or len(set(rules)) < len(rules):
        raise bad("pretrain.tracks.corners", corners,
                  f"must be one of {', '.join(CORNERS)}, or a list of distinct ones")
    builtin = get(cfg, "pretrain.tracks.builtin")
    if not isinstance(builtin, list) or any(t not in BUILTIN_TRACKS for t in builtin):
        raise bad("pretrain.tracks.builtin", builtin, f"must be a list of built-in tracks ({', '.join(BUILTIN_TRACKS)})")
    if get(cfg, "pretrain.tracks.generated") == 0 and not builtin:
        raise bad("pretrain.tracks.generated", 0, "needs > 0 with no pretrain.tracks.builtin: there is no track to train on")
    for key in dataclasses.fields(DomainRanges):
        pair(cfg, f"pretrain.randomise.{key.name}", "low, high")
    DomainRanges.from_mapping(get(cfg, "pretrain.randomise"))
    address = get(cfg, "pretrain.ray.address")
    if address is not None and not isinstance(address, str):
        raise bad("pretrain.ray.address", address, 'must be null, "local", "auto" or a ray:// address')


def validate_pretrain_config(cfg: dict) -> None:
    """A pretrain config: its train part as :func:`validate_train_config` checks it, and ``pretrain``."""
    validate_train_config(cfg)
    check_pretrain(cfg)
