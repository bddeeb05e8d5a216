"""Classical base controllers (numpy, the pursuit law compiled with numba): Pure Pursuit, MAP, Follow-the-Gap."""
from __future__ import annotations

from dataclasses import fields
from typing import Any, Callable, Mapping

from controllers.base import Controller
from controllers.ftg import FTG, FTGParams, build_ftg
from controllers.map import MAPController, build_map
from controllers.pure_pursuit import PurePursuit, PursuitParams


def _params(cls, cfg: Mapping[str, Any], skip: tuple[str, ...] = ("name",)) -> Any:
    known = {f.name for f in fields(cls)}
    extra = set(cfg) - known - set(skip)
    if extra:
        raise ValueError(f"unknown parameter(s) for controller {cfg.get('name')!r}: {', '.join(sorted(extra))}")
    return cls(**{k: v for k, v in cfg.items() if k in known})


def _pp(cfg, track, vehicle, tires_name) -> Controller:
    return PurePursuit(track.raceline, _params(PursuitParams, {**cfg, "wheelbase": vehicle.wheelbase}))


def _mpc(cfg, track, vehicle, tires_name) -> Controller:
    from controllers.mpc import build_mpc  # CasADi is imported only when an MPC is built

    return build_mpc(cfg, track, vehicle, tires_name)


# Builders take (config, track, vehicle parameters, tire preset name).
CONTROLLERS: dict[str, Callable[..., Controller]] = {"pp": _pp, "map": build_map, "ftg": build_ftg, "mpc": _mpc}


def make_controller(cfg: Mapping[str, Any], track, vehicle, tires_name: str) -> Controller:
    """Build the controller named ``cfg['name']`` with the remaining keys as its parameters."""
    name = cfg.get("name")
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; available: {', '.join(sorted(CONTROLLERS))}")
    return CONTROLLERS[name](cfg, track, vehicle, tires_name)


__all__ = ["Controller", "CONTROLLERS", "make_controller", "FTG", "FTGParams", "MAPController", "PurePursuit", "PursuitParams"]
