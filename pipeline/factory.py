"""Build the pipeline's objects (tires, track, car, controller) from the Hydra config."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping

from omegaconf import DictConfig, OmegaConf

import controllers
from controllers.base import Controller
from envs.car import Car
from envs.rl_env import Curricula, EventLog, RacingEnv, RLConfig
from envs.sim import LidarConfig, SimCar, SimEffects, TireParams, VehicleParams
from envs.tracks import Track, load_track

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


def _plain(cfg: Any) -> dict:
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    return dict(cfg or {})


def make_tires(cfg: Mapping) -> TireParams:
    return TireParams.from_mapping(_plain(cfg), source="tires config")


def make_track(cfg: Mapping, tires: TireParams) -> Track:
    c = _plain(cfg)
    return load_track(c["name"], centerline=c.get("centerline"), raceline=c.get("raceline"), tires=tires,
                      raceline_margin=c.get("raceline_margin", 0.3), planning_margin=c.get("planning_margin", 0.85))


def make_vehicle(env_cfg: Mapping) -> VehicleParams:
    return VehicleParams.from_mapping(_plain(env_cfg).get("vehicle"))


def make_car(env_cfg: Mapping, track: Track, tires: TireParams, seed: int = 0, realtime: bool = False) -> Car:
    """The car of ``env_cfg``: the simulator (``realtime`` runs it on the wall clock, the car's exact
    timing) or, for ``env=ros``, the real car over ROS 2 (always on its own clock)."""
    c = _plain(env_cfg)
    name = c.get("name", "sim")
    if name == "ros":
        from envs.ros.runtime import require_ros

        require_ros()  # without the ROS extra: RosUnavailable, saying how to install it
        from envs.ros.car import shared_car
        from envs.ros.config import RosConfig

        return shared_car(RosConfig.from_mapping(c.get("ros")), VehicleParams.from_mapping(c.get("vehicle")))
    if name != "sim":
        raise ValueError(f"unknown env {name!r}; use env=sim or env=ros")
    lidar = c.get("lidar")
    return SimCar(track, VehicleParams.from_mapping(c.get("vehicle")), tires, SimEffects.from_mapping(c.get("effects")),
                  LidarConfig(**lidar) if lidar is not None else None, dt=float(c.get("dt", 0.005)), seed=seed,
                  realtime=realtime)


def make_controller(cfg: Mapping, track: Track, vehicle: VehicleParams, tires: TireParams) -> Controller:
    return controllers.make_controller(_plain(cfg), track, vehicle, tires.name)


def make_rl_config(cfg: Mapping) -> RLConfig:
    """RLConfig from the ``rl`` config node (tuples arrive as lists from YAML)."""
    c = {k: tuple(v) if isinstance(v, list) else v for k, v in _plain(cfg).items()}
    return RLConfig(**c)


def make_rl_env(cfg: Mapping, seed: int = 0, events: Path | None = None, gate=None, curricula: Curricula | None = None,
                curricula_file: Path | None = None, budget_s: float | None = None) -> RacingEnv:
    """The racing RL env of a full train/evaluate config: car, track, base and recovery controllers."""
    c = _plain(cfg)
    tires = make_tires(c["tires"])
    track = make_track(c["track"], tires)
    car = make_car(c["env"], track, tires, seed=seed, realtime=bool(c.get("realtime", False)))
    vehicle = make_vehicle(c["env"])
    rl = make_rl_config(c["rl"])
    if c["controller"]["name"] == "none":  # no base controller: end-to-end learning
        rl = dataclasses.replace(rl, mode="e2e")
    base = None if c["controller"]["name"] == "none" else make_controller(c["controller"], track, vehicle, tires)
    if c["controller"]["name"] == "mpc" and rl.mode == "residual":
        raise ValueError("MPC is a reference controller, not a residual base (its constraints fight the residual); "
                         "use controller=pp|map|ftg")
    # The base drives back after a terminal (the paper's state machine) when it follows the raceline;
    # FTG only reacts to the LiDAR: facing the wrong way it drives the track backwards, and off the
    # track it follows the open space, so it would never realign. E2E has no base at all.
    recovery = base if base is not None and base.uses_raceline else make_controller(c["recovery"], track, vehicle, tires)
    return RacingEnv(car, track, base, recovery, rl, EventLog(events), gate, curricula, curricula_file, budget_s)
