"""The physical world from a config mapping (Hydra's or a plain dict): tires, track, vehicle, car.

The one place where config nodes become core objects; ``rl_env.factory`` adds the controllers and
the RL environment on top, the simulator's ROS node (``envs.ros.sim_node``) uses it as it is.
"""
from __future__ import annotations

import dataclasses
from dataclasses import fields
from typing import Any, Mapping

from omegaconf import DictConfig, OmegaConf

from envs.car import Car
from envs.sim import LidarConfig, SimCar, SimEffects, TireParams, VehicleParams
from envs.tracks import RACELINE_SPEEDS, Track, load_track
from envs.tracks.generate import generate_centerline


def plain(cfg: Any) -> dict:
    """A config node as a plain dict (resolved), or a copy of a mapping."""
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    return dict(cfg or {})


class ConfigError(ValueError):
    """A config node with missing or unknown keys."""


def from_mapping(cls, node: Mapping[str, Any], where: str):
    """``cls(**node)`` with a one-line error naming the missing or unknown keys of ``where``."""
    names = {f.name for f in fields(cls)}
    required = {f.name for f in fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
    unknown, missing = set(node) - names, required - set(node)
    if unknown or missing:
        parts = ([f"unknown key(s) {', '.join(sorted(unknown))}"] if unknown else []) + (
            [f"missing key(s) {', '.join(sorted(missing))}"] if missing else [])
        raise ConfigError(f"{where}: {'; '.join(parts)}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in node.items()})


def make_tires(cfg: Mapping) -> TireParams:
    return TireParams.from_mapping(plain(cfg), source="tires config")


def make_track(cfg: Mapping, tires: TireParams) -> Track:
    c = plain(cfg)
    speeds = c.get("raceline_speeds", "replan")
    if speeds not in RACELINE_SPEEDS:
        raise ConfigError(f"track.raceline_speeds={speeds}: must be one of {', '.join(RACELINE_SPEEDS)} "
                          "(replan: the raceline file's speed profile for the tires; file: its own speeds)")
    centerline = c.get("centerline")
    if "length" in c:  # track=generated: the circuit of (seed, length, width, noise, width_scale, corners)
        # width_scale and corners are absent from the track configs of runs made before they existed
        scale, corners = c.get("width_scale", 1.0), c.get("corners", "standard")
        try:
            centerline = generate_centerline(int(c["seed"]), float(c["length"]), c["width"], float(c["noise"]),
                                             float(scale), corners)
        except (TypeError, ValueError) as e:
            raise ConfigError(f"track=generated (seed={c['seed']}, length={c['length']}, width={c['width']}, "
                              f"noise={c['noise']}, width_scale={scale}, corners={corners}): {e}") from None
    return load_track(c["name"], centerline=centerline, raceline=c.get("raceline"), tires=tires,
                      raceline_margin=c.get("raceline_margin", 0.3), planning_margin=c.get("planning_margin", 0.85),
                      raceline_speeds=speeds)


def make_vehicle(env_cfg: Mapping) -> VehicleParams:
    return VehicleParams.from_mapping(plain(env_cfg).get("vehicle"))


def make_car(env_cfg: Mapping, track: Track, tires: TireParams, seed: int = 0, realtime: bool = False) -> Car:
    """The car of ``env_cfg``: the simulator (``realtime`` runs it on the wall clock, the car's exact
    timing) or, for ``env=ros``, the real car over ROS 2 (always on its own clock)."""
    c = plain(env_cfg)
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
