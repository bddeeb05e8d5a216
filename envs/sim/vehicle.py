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
        """From a mapping with ``mu`` and ``front``/``rear`` Pacejka ``B, C, D, E`` (``name`` optional), or
        ``file``: a preset name or YAML path. Every problem is a one-line ``ValueError`` naming ``source``."""
        if not isinstance(m, Mapping):
            raise ValueError(f"{source}: tire parameters must be a mapping with mu and front/rear B, C, D, E, "
                             f"got {type(m).__name__}")
        m = dict(m)
        if m.get("file"):
            return load_tires(m["file"])
        unknown = set(m) - TIRE_KEYS
        if unknown:
            raise ValueError(f"{source}: unknown tire key(s) {', '.join(sorted(map(str, unknown)))}; "
                             f"known: {', '.join(sorted(TIRE_KEYS))}")
        missing = [k for k in ("mu", "front", "rear") if k not in m]
        if missing:
            raise ValueError(f"{source}: tire parameters need mu and front/rear B, C, D, E (missing {', '.join(missing)})")
        return cls(name=str(m.get("name") or "custom"), mu=_positive(m["mu"], "mu", source),
                   front=_pacejka(m["front"], "front", source), rear=_pacejka(m["rear"], "rear", source))


TIRE_KEYS = {"name", "mu", "front", "rear", "file"}


def _number(v: Any, key: str, source: str) -> float:
    if isinstance(v, str):  # YAML 1.1 reads 1e-3 (no dot) as a string
        try:
            v = float(v)
        except ValueError:
            raise ValueError(f"{source}: {key}={v!r} is not a number") from None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{source}: {key}={v!r} is not a number")
    if not np.isfinite(v):
        raise ValueError(f"{source}: {key}={v} is not finite")
    return float(v)


def _positive(v: Any, key: str, source: str) -> float:
    x = _number(v, key, source)
    if x <= 0:
        raise ValueError(f"{source}: {key}={v} must be > 0")
    return x


def _pacejka(node: Any, axle: str, source: str) -> Pacejka:
    """B, C, D > 0 (stiffness, shape, peak), E any finite number (curvature)."""
    if not isinstance(node, Mapping):
        raise ValueError(f"{source}: {axle} must be a mapping {{B, C, D, E}}, got {node!r}")
    unknown, missing = set(node) - set("BCDE"), [k for k in "BCDE" if k not in node]
    if unknown or missing:
        raise ValueError(f"{source}: {axle} needs exactly B, C, D, E"
                         + (f" (unknown {', '.join(sorted(map(str, unknown)))})" if unknown else "")
                         + (f" (missing {', '.join(missing)})" if missing else ""))
    return Pacejka(**{k: (_number if k == "E" else _positive)(node[k], f"{axle}.{k}", source) for k in "BCDE"})


def load_tires(name_or_path: str | Path) -> TireParams:
    """A preset name (``turbo``, ``tpu``) or the path of a YAML file with the same keys."""
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        path = TIRES_DIR / f"{name_or_path}.yaml"
        if not path.is_file():
            presets = sorted(p.stem for p in TIRES_DIR.glob("*.yaml"))
            raise ValueError(f"unknown tire preset {str(name_or_path)!r}; available: {', '.join(presets)} (or a YAML file path)")
    if not path.is_file():
        raise ValueError(f"tire parameter file not found: {path}" + (" (a directory)" if path.is_dir() else ""))
    try:
        data = yaml.safe_load(path.read_text())
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file (tire parameters are YAML)") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or type(e).__name__
        raise ValueError(f"{path}: not valid YAML{where}: {problem}") from None
    if data is None:
        raise ValueError(f"{path}: empty tire parameter file (needs mu and front/rear B, C, D, E)")
    if isinstance(data, dict):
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
    def from_mapping(cls, m: Mapping[str, Any] | None, where: str = "env.vehicle") -> "VehicleParams":
        """From the ``vehicle`` node (missing keys keep the defaults); a one-line ``ValueError`` names
        ``where.<key>``, its value and what is allowed."""
        if m is not None and not isinstance(m, Mapping):
            raise ValueError(f"{where}: must be a mapping of vehicle parameters, got {type(m).__name__}")
        m = dict(m or {})
        known = {f.name for f in fields(cls)}
        unknown = set(m) - known
        if unknown:
            raise ValueError(f"unknown vehicle parameter(s): {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
        for key, v in m.items():
            if key == "load_transfer":
                if not isinstance(v, bool):
                    raise ValueError(f"{where}.{key}={v!r}: must be true or false")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ValueError(f"{where}.{key}={v!r}: must be a finite number")
            rule, ok = VEHICLE_RULES.get(key, ("> 0", lambda x: x > 0))
            if not ok(v):
                raise ValueError(f"{where}.{key}={v}: must be {rule}")
        p = cls(**m)
        if p.v_kin >= p.v_dyn:
            raise ValueError(f"{where}.v_kin={p.v_kin}, v_dyn={p.v_dyn}: the kinematic blend needs v_kin < v_dyn")
        return p


# what a vehicle parameter must be (every other number: > 0)
VEHICLE_RULES = {
    "h_cg": (">= 0 (m)", lambda x: x >= 0),
    "a_min": ("< 0 (m/s^2, braking)", lambda x: x < 0),
    "v_kin": (">= 0 (m/s)", lambda x: x >= 0),
    "steer_time_constant": (">= 0 (s)", lambda x: x >= 0),
    "max_steer": ("in (0, 1.5) (rad)", lambda x: 0 < x < 1.5),
}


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

