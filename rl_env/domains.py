"""Domain randomisation for pretraining a generalist policy: every episode on another track and car.

A :class:`Domain` is one (track, car) condition drawn from :class:`DomainRanges`: a circuit of the
pool (generated circuits, and built-in tracks only if asked: by default they are held out for the
zero-shot test), the floor's grip against the tires', the car's tire-curve stiffness (Pacejka B of
both axles), actuation delay, servo lag, mass and the state estimate's noise. The raceline planner,
the base controller and the recovery know only the nominal car of the config (its tires and vehicle),
as on a real car whose grip and delay nobody measured exactly.

:class:`DomainRandomisedEnv` is a gymnasium env that starts every episode in a freshly drawn domain
(a standing start on the start line) and ends an episode after ``episode_s`` of driving, so that no
domain holds the policy for long. A track is built (raceline and speed profile planned, 1-6 s) once
per process and kept; its domains' cars and controllers are built per episode (milliseconds).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import gymnasium as gym
import numpy as np

from envs.sim import TireParams
from envs.tracks import Track
from envs.world import ConfigError, from_mapping, make_tires, make_track, plain
from rl_env.env import Curricula, RacingEnv
from rl_env.factory import generated_track, group_config, make_rl_env, make_world, rl_config

Range = tuple[float, float]


@dataclass(frozen=True)
class DomainRanges:
    """Uniform ranges of a domain's car (``pretrain.randomise``); factors apply to the config's nominal values."""

    mu_scale: Range = (0.85, 1.15)            # floor grip against the tires' mu
    tire_stiffness: Range = (0.85, 1.15)      # factor on Pacejka B (front and rear): the tire curve's shape
    actuation_delay: Range = (0.01, 0.04)     # s
    steer_time_constant: Range = (0.04, 0.09)  # s, servo lag
    mass: Range = (0.9, 1.1)                  # factor
    noise: Range = (0.5, 2.0)                 # factor on every state-estimate noise std

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any]) -> "DomainRanges":
        ranges = from_mapping(cls, m, "pretrain.randomise")
        for f in dataclasses.fields(cls):
            lo, hi = getattr(ranges, f.name)
            if not 0.0 <= lo <= hi:
                raise ConfigError(f"pretrain.randomise.{f.name}=[{lo}, {hi}]: must be [low, high] with 0 <= low <= high")
        return ranges


@dataclass(frozen=True)
class Domain:
    """One episode's condition: a track of the pool and the car's values (see :class:`DomainRanges`)."""

    track: str
    mu_scale: float
    tire_stiffness: float
    actuation_delay: float
    steer_time_constant: float
    mass: float
    noise: float


LENGTH_SPREADS = ("uniform", "log")  # pretrain.tracks.spread: how the pool's circuit lengths are drawn


def corner_rules(corners: str | Sequence[str]) -> list:
    """``pretrain.tracks.corners`` as a list of rules: one rule, or a list of them (a pool of each)."""
    return list(corners) if isinstance(corners, Sequence) and not isinstance(corners, str) else [corners]


def track_pool(generated: int, seed: int, lengths: Range, builtin: list[str] = (), spread: str = "uniform",
               width_scale: Range = (1.0, 1.0), corners: str | Sequence[str] = "standard") -> list[dict]:
    """The track configs of pretraining: ``generated`` circuits (seeds ``seed``, ``seed + 1``, ..., lengths
    drawn from ``lengths`` with ``seed``: uniformly, or log-uniformly, as many 30-60 m lab tracks as 250-500 m
    circuits; a factor on their widths drawn uniformly from ``width_scale``; the generator's corner rule
    ``corners``) and the built-in tracks named in ``builtin``. A list of rules gives those circuits under each
    rule in turn (the pool of one rule, then the next), so a mixed pool holds every single-rule pool whole."""
    rng = np.random.default_rng(seed)
    metres = np.exp(rng.uniform(*np.log(lengths), generated)) if spread == "log" else rng.uniform(*lengths, generated)
    scales = rng.uniform(*width_scale, generated)  # drawn after the lengths: a pool's lengths do not depend on it
    pool = [generated_track(f"{seed + i}:{int(round(m))}", round(float(w), 3), rule)
            for rule in corner_rules(corners) for i, (m, w) in enumerate(zip(metres, scales))]
    return pool + [group_config("track", name) for name in builtin]


def pool_of_config(tracks: Mapping[str, Any]) -> list[dict]:
    """The pool of a ``pretrain.tracks`` config node (a run's, or a checkpoint's provenance): :func:`track_pool`.
    A provenance written before ``spread``, ``width_scale`` and ``corners`` existed drew uniform lengths, unscaled
    widths and standard corners."""
    return track_pool(tracks["generated"], tracks["seed"], tuple(tracks["lengths"]), tracks["builtin"],
                      tracks.get("spread", "uniform"), tuple(tracks.get("width_scale", (1.0, 1.0))),
                      tracks.get("corners", "standard"))


def sample_domain(rng: np.random.Generator, ranges: DomainRanges, tracks: list[str]) -> Domain:
    draw = {f.name: float(rng.uniform(*getattr(ranges, f.name))) for f in dataclasses.fields(ranges)}
    return Domain(track=tracks[int(rng.integers(len(tracks)))], **draw)


def car_of(cfg: Mapping, domain: Domain) -> dict:
    """The car a domain drives: the config's ``env`` with the domain's grip, delay, servo lag, mass and noise,
    and the config's tires with the domain's stiffness (``rl_env.factory.make_world(car=...)``)."""
    env = plain(cfg["env"])
    effects = {**env["effects"], "mu_scale": env["effects"]["mu_scale"] * domain.mu_scale,
               "actuation_delay": domain.actuation_delay}
    for key in [k for k in effects if k.startswith("noise_")]:
        effects[key] = effects[key] * domain.noise
    vehicle = {**env["vehicle"], "steer_time_constant": domain.steer_time_constant, "m": env["vehicle"]["m"] * domain.mass}
    tires: TireParams = make_tires(cfg["tires"])
    stiffer = {axle: dataclasses.replace(getattr(tires, axle), B=getattr(tires, axle).B * domain.tire_stiffness)
               for axle in ("front", "rear")}
    return {"env": {**env, "effects": effects, "vehicle": vehicle}, "tires": dataclasses.replace(tires, **stiffer)}


class DomainRandomisedEnv(gym.Env):
    """A :class:`~rl_env.env.RacingEnv` in a new domain every episode; the curricula (heading filter, E2E speed)
    go on across domains. ``info["domain"]`` is the episode's :class:`Domain`, ``info["stream"]`` the env's number
    (which collector worker's transitions these are: the buffer's write steps keep state per stream)."""

    metadata = {"render_modes": []}

    def __init__(self, cfg: Mapping, tracks: list[dict], ranges: DomainRanges, episode_s: float, seed: int = 0,
                 stream: int = 0):
        self.cfg = plain(cfg)
        self.tracks = {t["name"]: t for t in tracks}
        if not self.tracks:
            raise ConfigError("pretraining needs at least one track (pretrain.tracks.generated > 0 or pretrain.tracks.builtin)")
        self.ranges, self.episode_s, self.stream = ranges, float(episode_s), int(stream)
        self.rng = np.random.default_rng(seed)
        rl = rl_config(self.cfg)
        self.curricula = Curricula(rl.psi_filter[0], rl.e2e_alpha[0])
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (rl.obs_size,), np.float32)
        self._built: dict[str, Track] = {}
        self.env: RacingEnv | None = None
        self.domain: Domain | None = None
        self._t0 = 0.0

    def _make(self, domain: Domain, seed: int) -> RacingEnv:
        track_cfg = self.tracks[domain.track]
        cfg = {**self.cfg, "track": track_cfg}
        if domain.track not in self._built:
            self._built[domain.track] = make_track(track_cfg, make_tires(cfg["tires"]))
        world = make_world(cfg, seed=seed, track=self._built[domain.track], car=car_of(cfg, domain))
        return make_rl_env(cfg, seed=seed, curricula=self.curricula, world=world)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.domain = sample_domain(self.rng, self.ranges, sorted(self.tracks))
        episode_seed = int(self.rng.integers(2**31 - 1))
        self.env = self._make(self.domain, episode_seed)
        obs, info = self.env.reset(seed=episode_seed)
        self._t0 = self.env.car.now()
        return obs, {**info, "domain": self.domain, "stream": np.int64(self.stream)}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        truncated = truncated or self.env.car.now() - self._t0 >= self.episode_s
        return obs, reward, terminated, truncated, {**info, "domain": self.domain, "stream": np.int64(self.stream)}
