"""Vehicle and tire parameters of the single-track model, and loading of tire presets/files."""
from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

TIRES_DIR = Path(__file__).resolve().parents[2] / "conf" / "tires"
G = 9.81


@dataclass(frozen=True)
class Pacejka:
    """Magic-formula coefficients: F_y = -mu F_z D sin(C atan(B a - E (B a - atan(B a))))."""

    B: float
    C: float
    D: float
    E: float


@dataclass(frozen=True)
class TireParams:
    name: str
    mu: float
    front: Pacejka
    rear: Pacejka

    @property
    def a_lat_max(self) -> float:
        """Grip limit of the weaker axle (m/s^2): the top of the g-g diagram."""
        return self.mu * G * min(self.front.D, self.rear.D)

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any], source: str = "<config>") -> "TireParams":
        m = dict(m)
        if m.get("file"):
            return load_tires(m["file"])
        try:
            return cls(
                name=str(m.get("name", "custom")),
                mu=float(m["mu"]),
                front=Pacejka(**{k: float(m["front"][k]) for k in "BCDE"}),
                rear=Pacejka(**{k: float(m["rear"][k]) for k in "BCDE"}),
            )
        except (KeyError, TypeError) as e:
            raise ValueError(f"{source}: tire parameters need mu and front/rear B, C, D, E (missing {e})") from None


def load_tires(name_or_path: str | Path) -> TireParams:
    """A preset name (``turbo``, ``tpu``) or the path of a YAML file with the same keys."""
    path = Path(name_or_path)
    if not path.suffix:
        path = TIRES_DIR / f"{name_or_path}.yaml"
        if not path.is_file():
            presets = sorted(p.stem for p in TIRES_DIR.glob("*.yaml"))
            raise ValueError(f"unknown tire preset {str(name_or_path)!r}; available: {', '.join(presets)} (or a YAML file path)")
    if not path.is_file():
        raise ValueError(f"tire parameter file not found: {path}")
    data = yaml.safe_load(path.read_text()) or {}
    data.pop("file", None)
    return TireParams.from_mapping(data, source=str(path))


@dataclass(frozen=True)
class VehicleParams:
    """Chassis and actuator parameters; defaults are a real F1TENTH car's identified values."""

    m: float = 3.54
    I_z: float = 0.05797
    l_f: float = 0.162
    l_r: float = 0.145
    h_cg: float = 0.014
    width: float = 0.31
    length: float = 0.58
    max_steer: float = 0.4189
    max_steer_rate: float = 3.2
    steer_time_constant: float = 0.06
    speed_kp: float = 10.0
    a_max: float = 7.5
    a_min: float = -8.3
    v_max: float = 10.0
    load_transfer: bool = True
    # Below v_kin the model is purely kinematic, above v_dyn purely dynamic (smoothstep blend):
    # slip angles are singular at v_x -> 0 and the tire ODE is stiff at low speed.
    v_kin: float = 0.8
    v_dyn: float = 2.0

    @property
    def wheelbase(self) -> float:
        return self.l_f + self.l_r

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any] | None) -> "VehicleParams":
        m = dict(m or {})
        known = {f.name for f in fields(cls)}
        unknown = set(m) - known
        if unknown:
            raise ValueError(f"unknown vehicle parameter(s): {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
        return cls(**m)


# Layout of the flat parameter vector handed to the numba kernels.
P_M, P_IZ, P_LF, P_LR, P_H, P_MU, P_BF, P_CF, P_DF, P_EF, P_BR, P_CR, P_DR, P_ER = range(14)
P_TAU, P_RATE, P_KP, P_AMAX, P_AMIN, P_VMAX, P_VKIN, P_VDYN, P_LT, P_MAXSTEER = range(14, 24)


def param_vector(vehicle: VehicleParams, tires: TireParams, mu_scale: float = 1.0) -> np.ndarray:
    f, r = tires.front, tires.rear
    return np.array([
        vehicle.m, vehicle.I_z, vehicle.l_f, vehicle.l_r, vehicle.h_cg, tires.mu * mu_scale,
        f.B, f.C, f.D, f.E, r.B, r.C, r.D, r.E,
        vehicle.steer_time_constant, vehicle.max_steer_rate, vehicle.speed_kp, vehicle.a_max, vehicle.a_min,
        vehicle.v_max, vehicle.v_kin, vehicle.v_dyn, float(vehicle.load_transfer), vehicle.max_steer,
    ], dtype=np.float64)

