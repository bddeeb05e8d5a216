"""The world with its controllers and the RL environment, from a full train/evaluate config.

    world = make_world(cfg, seed=0)          # tires, track, vehicle, car, base controller
    env = make_rl_env(cfg, seed=0)           # the residual (or E2E) RacingEnv on top of it

The single place that decides which controller drives (the base, or none: E2E) and which one
recovers after a terminal.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

from omegaconf import OmegaConf

import controllers
from controllers.base import Controller
from controllers.pure_pursuit import PursuitBase
from controllers.recovery import YawRateFeedback
from envs.car import Car
from envs.sim import TireParams, VehicleParams
from envs.tracks import Track
from envs.world import ConfigError, from_mapping, make_car, make_tires, make_track, make_vehicle, plain
from rl_env.env import Curricula, EventLog, RacingEnv, RLConfig
from rl_env.safety import LAST_RESORTS, SAFETY_MODES, STORED_ACTIONS, SafetyConfig, SafetyFilter

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
E2E_CONTROLLER = "none"  # controller=none: no base controller, end-to-end learning


def config_options(group: str) -> list[str]:
    """The built-in options of a config group (``conf/<group>/*.yaml``)."""
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def group_config(group: str, name: str) -> dict:
    """A built-in option of a config group (``conf/<group>/<name>.yaml``) as a plain dict."""
    path = CONF_DIR / group / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"{group}={name!r} is not a built-in option; choose one of {config_options(group)}")
    return OmegaConf.to_container(OmegaConf.load(path), resolve=True)  # type: ignore[return-value]


def generated_track(spec: str, width_scale: float = 1.0, corners: str = "standard") -> dict:
    """The track config of the generated circuit ``"SEED:LENGTH"``, as ``track=generated track.seed=SEED
    track.length=LENGTH track.width_scale=... track.corners=...`` composes it (its name from
    ``conf/track/generated.yaml``)."""
    seed, _, length = spec.partition(":")
    try:
        seed_n, length_m = int(seed), float(length)
    except ValueError:
        raise ValueError(f"{spec!r}: expected SEED:LENGTH, e.g. 11:250") from None
    node = OmegaConf.load(CONF_DIR / "track" / "generated.yaml")
    node.seed, node.length = seed_n, int(length_m) if length_m.is_integer() else length_m
    node.width_scale, node.corners = width_scale, corners
    if corners != "standard":  # another circuit of the same seed and length: its own name in pools and tables
        node.name = f"{node.name}_{corners}"  # attribute access resolves the name's interpolation
    return OmegaConf.to_container(node, resolve=True)  # type: ignore[return-value]


def is_e2e(cfg: Mapping) -> bool:
    """Whether a train config learns end to end (no base controller) rather than a residual."""
    c = plain(cfg)
    return c["controller"]["name"] == E2E_CONTROLLER or c.get("rl", {}).get("mode") == "e2e"


def default_config(overrides: Sequence[str] = (), name: str = "train") -> dict:
    """A config of ``conf/`` composed with Hydra (``conf/<name>.yaml`` and Hydra-style ``overrides``,
    e.g. ``["controller=pp", "rl.penalty=5"]``), resolved to a plain dict: what a command line gets.
    Works inside and outside a running Hydra app."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():  # inside a Hydra app or another compose
        return plain(compose(name, overrides=list(overrides)))
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return plain(compose(name, overrides=list(overrides)))


def make_rl_config(cfg: Mapping) -> RLConfig:
    """RLConfig from the ``rl`` config node, its keys checked."""
    return from_mapping(RLConfig, plain(cfg), "rl")


def rl_config(cfg: Mapping) -> RLConfig:
    """The RL settings of a full train config, its mode decided by :func:`is_e2e`."""
    c = plain(cfg)
    return dataclasses.replace(make_rl_config(c["rl"]), mode="e2e" if is_e2e(c) else "residual")


def make_controller(cfg: Mapping, track: Track, vehicle: VehicleParams, tires: TireParams) -> Controller:
    return controllers.make_controller(plain(cfg), track, vehicle, tires.name)


@dataclass
class World:
    """What a run drives in: the tires, the track (with its raceline), the vehicle, the car, and
    the base controller of the config (None for E2E)."""

    tires: TireParams
    track: Track
    vehicle: VehicleParams
    car: Car
    controller: Controller | None


def make_world(cfg: Mapping, seed: int = 0, controller: Mapping | None = None, track: Track | None = None,
               car: Mapping | None = None) -> World:
    """tires -> track -> car -> controller from a config with ``tires``, ``track``, ``env`` and
    ``controller`` nodes (``controller`` replaces the config's own). ``track``: one built before (the same
    config's). ``car``: the car's own physics where it differs from what the planner and the controllers know
    (``{"env": ..., "tires": TireParams}``: domain randomisation, ``rl_env.domains``)."""
    c = plain(cfg)
    tires = make_tires(c["tires"])
    track = track or make_track(c["track"], tires)
    car_env, car_tires = (car["env"], car["tires"]) if car is not None else (c["env"], tires)
    car = make_car(car_env, track, car_tires, seed=seed, realtime=bool(c.get("realtime", False)))
    vehicle = make_vehicle(c["env"])
    ctrl = plain(controller) if controller is not None else c["controller"]
    base = None if ctrl["name"] == E2E_CONTROLLER else make_controller(ctrl, track, vehicle, tires)
    return World(tires, track, vehicle, car, base)


def check_residual_base(cfg: Mapping) -> None:
    """The MPC is a reference controller, not a residual base: its constraints fight the residual."""
    c = plain(cfg)
    if c["controller"]["name"] == "mpc" and rl_config(c).mode == "residual":
        raise ConfigError("controller=mpc: MPC is a reference controller, not a residual base (its constraints fight "
                          "the residual); use controller=pp|map|ftg")


def make_recovery(cfg: Mapping, base: Controller | None, track: Track, vehicle: VehicleParams,
                  tires: TireParams) -> Controller:
    """The controller that drives back after a terminal: the base itself when it follows the raceline
    (the paper's state machine), else ``cfg['recovery']``. FTG only reacts to the LiDAR: facing the wrong
    way it drives the track backwards, and off the track it follows the open space, so it would never
    realign. E2E has no base at all."""
    if base is not None and base.uses_raceline:
        return base
    return make_controller(plain(cfg)["recovery"], track, vehicle, tires)


def safety_mode(cfg: Mapping) -> str:
    """The config's ``safety`` choice; a run saved before the group existed had the paper's heading filter."""
    name = plain(cfg).get("safety", {"name": "heading"})["name"]
    if name not in SAFETY_MODES:
        raise ConfigError(f"safety={name}: must be one of {', '.join(SAFETY_MODES)}")
    return name


def safety_config(cfg: Mapping) -> SafetyConfig:
    """The model filter's settings of a ``safety=model`` config, checked."""
    c = plain(cfg)
    raw = dict(c["safety"])
    raw.setdefault("heading", False)  # a run saved before the key existed trained without the limit
    if raw["heading"] is None:  # saved while the default was null: E2E only
        raw["heading"] = c["rl"]["mode"] == "e2e"
    s = from_mapping(SafetyConfig, raw, "safety")
    for key in ("heading", "hold"):
        if not isinstance(getattr(s, key), bool):
            raise ConfigError(f"safety.{key}={getattr(s, key)}: must be true or false")
    if s.heading_margin > 0 and not s.heading:
        raise ConfigError(f"safety.heading_margin={s.heading_margin}: it applies with safety.heading=true")
    if s.hold and is_e2e(c):
        raise ConfigError("safety.hold=true: it applies in residual mode (E2E's fallback is a controller, not a residual)")
    if s.last_resort not in LAST_RESORTS:
        raise ConfigError(f"safety.last_resort={s.last_resort}: must be one of {', '.join(LAST_RESORTS)}")
    if s.last_resort != "backup" and is_e2e(c):
        raise ConfigError(f"safety.last_resort={s.last_resort}: it applies in residual mode (E2E's fallback is a "
                          "controller, itself predicted)")
    psi_min = c["rl"]["psi_filter"][0]
    if s.heading_margin >= psi_min:
        raise ConfigError(f"safety.heading_margin={s.heading_margin}: must be below the heading filter's narrowest "
                          f"limit, rl.psi_filter[0]={psi_min:.4f}")
    if s.action not in STORED_ACTIONS:
        raise ConfigError(f"safety.action={s.action}: must be one of {', '.join(STORED_ACTIONS)}")
    for key, ok in (("horizon", s.horizon > 0), ("margin", s.margin >= 0), ("budget_ms", s.budget_ms > 0),
                    ("delay", s.delay >= 0), ("penalty", s.penalty >= 0), ("heading_margin", s.heading_margin >= 0)):
        if not ok:
            raise ConfigError(f"safety.{key}={getattr(s, key)}: must be {'> 0' if key in ('horizon', 'budget_ms') else '>= 0'}")
    if not s.scales or any(not 0.0 <= v <= 1.0 for v in s.scales):
        raise ConfigError(f"safety.scales={list(s.scales)}: must be a non-empty list of values in [0, 1]")
    return s


def check_filterable(base: Controller | None, recovery: Controller) -> None:
    """The model filter predicts the raceline controllers (PP, MAP), whose commands need no LiDAR scan."""
    for c in (base, recovery):
        if c is not None and not c.uses_raceline:
            raise ConfigError(f"safety=model: the filter predicts the raceline controllers (PP, MAP), not "
                              f"{type(c).__name__}, which drives on the LiDAR; use safety=heading")
        if c is not None and not isinstance(c, PursuitBase):
            raise ConfigError(f"safety=model: the filter predicts the pursuit controllers (PP, MAP) in its compiled "
                              f"rollouts, not {type(c).__name__}; use safety=heading or a pp/map base and recovery")


def on_wall_clock(cfg: Mapping) -> bool:
    """Whether the run drives on the wall clock: the real car, or the simulator with ``realtime=true``."""
    c = plain(cfg)
    return c["env"].get("name") == "ros" or bool(c.get("realtime", False))


def make_safety_filter(cfg: Mapping, s: SafetyConfig, world: World, recovery: Controller, rl: RLConfig) -> SafetyFilter:
    """The model filter of ``safety=model`` (settings ``s``) over the world's own track and nominal model (vehicle and
    tires as configured: a slipperier floor, ``env.effects.mu_scale``, is not known to it), stepping at the RL rate."""
    check_filterable(world.controller, recovery)
    return SafetyFilter(world.track, world.vehicle, world.tires, world.controller, recovery, horizon=s.horizon, margin=s.margin,
                        step_s=1.0 / rl.rl_rate_hz, dt=1.0 / rl.control_rate_hz, scales=s.scales,
                        budget_s=s.budget_ms / 1000.0, delay=s.delay,
                        rear_axle_offset=world.car.rear_axle_offset,
                        backup=(0.0, rl.speed_residual[0]) if world.controller is not None else (0.0, 0.0),
                        clock=time.perf_counter if on_wall_clock(cfg) else time.thread_time, hold=s.hold,
                        last_resort=s.last_resort)


def make_rl_env(cfg: Mapping, seed: int = 0, events: Path | None = None, gate=None, curricula: Curricula | None = None,
                curricula_file: Path | None = None, budget_s: float | None = None, frozen: bool = False,
                world: World | None = None) -> RacingEnv:
    """The racing RL env of a full train/evaluate config: car, track, base and recovery controllers;
    ``frozen`` for a deployment (curricula fixed at their end-of-training values); ``world``: one built
    before from the same config (:func:`make_world`)."""
    c = plain(cfg)
    check_residual_base(c)
    world = world or make_world(c, seed=seed)
    recovery = make_recovery(c, world.controller, world.track, world.vehicle, world.tires)
    rl, mode = rl_config(c), safety_mode(c)
    s = safety_config(c) if mode == "model" else None
    # the filter predicts the plain controller; the car is driven back with the yaw-rate loop on top
    driver = YawRateFeedback(recovery, world.vehicle.wheelbase, rl.recovery_yaw_gain)
    return RacingEnv(world.car, world.track, world.controller, driver, rl, EventLog(events), gate,
                     curricula, curricula_file, budget_s, frozen, heading_filter=mode != "none",
                     safety=make_safety_filter(c, s, world, recovery, rl) if s is not None else None, safety_cfg=s)
