"""MAP, Model- and Acceleration-based Pursuit (Becker et al., ICRA 2023, ForzaETH).

Same look-ahead point and speed law as Pure Pursuit, but the steering angle comes from the tire
model instead of the no-slip geometry: the look-ahead point asks for the lateral acceleration
a_lat = 2 v^2 sin(eta) / L, and a look-up table of the model's steady-state cornering
(``controllers.map_lut``) gives the steering angle that produces it at the current speed. Near
the grip limit, where the tires slip, this steers more than PP would, and it never asks for more
than the steering at the table's maximum.
"""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any, Mapping

from controllers.map_lut import LUTS_DIR, SteeringLUT, read_lut
from controllers.pure_pursuit import MAP_LAW, PursuitBase, PursuitParams
from envs.sim.vehicle import VehicleParams
from envs.tracks.track import Raceline, Track


class MAPController(PursuitBase):
    """Pursuit with the steering angle from a steady-state lateral-acceleration table (``pure_pursuit.steering_law``)."""

    law = MAP_LAW

    def __init__(self, raceline: Raceline, lut: SteeringLUT, params: PursuitParams = PursuitParams()):
        self.lut = lut
        super().__init__(raceline, params, lut)


def lut_path(lut: str | Path | None, tires_name: str) -> Path:
    """The configured table, or (``lut`` None) the shipped one for the tire preset ``tires_name``."""
    if lut is not None:
        return Path(lut)
    path = LUTS_DIR / f"{tires_name}.csv"
    if not path.is_file():
        shipped = ", ".join(sorted(p.stem for p in LUTS_DIR.glob("*.csv")))
        raise ValueError(f"no shipped MAP look-up table for tires {tires_name!r} (shipped: {shipped}); generate one "
                         "with 'python -m controllers.map_lut --tires <preset or tire YAML> --out my_lut.csv' "
                         "and set controller.lut=my_lut.csv")
    return path


def build_map(cfg: Mapping[str, Any], track: Track, vehicle: VehicleParams, tires_name: str) -> MAPController:
    """MAP from its config (``conf/controller/map.yaml``): PursuitParams fields plus ``lut``."""
    known = {f.name for f in fields(PursuitParams)} - {"wheelbase"}
    extra = set(cfg) - known - {"name", "lut"}
    if extra:
        raise ValueError(f"unknown parameter(s) for controller 'map': {', '.join(sorted(extra))}")
    params = PursuitParams(**{k: v for k, v in cfg.items() if k in known}, wheelbase=vehicle.wheelbase)
    return MAPController(track.raceline, read_lut(lut_path(cfg.get("lut"), tires_name)), params)
