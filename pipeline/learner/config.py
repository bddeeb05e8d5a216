"""What the learner processes need from a run's config: the ``sac`` and ``algo`` nodes as they are
in ``conf/train.yaml`` (field names are the YAML keys), the sizes derived from the environment, and
the few constants of the process plumbing that no run sets."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

from envs.world import from_mapping
from losses.config import SACConfig


@dataclass(frozen=True)
class AlgoConfig:
    """The method's switches (``conf/train.yaml``, ``algo:``). ``async_`` is the YAML key ``async``
    (a Python keyword)."""

    async_: bool                # acting and training in separate processes (False: one loop)
    n_step: int                 # multi-step TD
    hdra: bool
    hdra_steps: int             # N
    utd: float                  # updates per env step in simulation
    sync_every_steps: int       # weight sync period in env steps (simulation)
    sync_period_s: float        # weight sync period on the wall clock (realtime / real car)
    update_rate_hz: float | None  # cap of the trainer on the wall clock in realtime mode; None: no cap
    max_lead_steps: float       # back-pressure: env steps acting may run ahead of training

    @classmethod
    def from_mapping(cls, node: Mapping[str, Any]) -> "AlgoConfig":
        node = dict(node)
        if "async" in node:
            node["async_"] = node.pop("async")
        return from_mapping(cls, node, "algo")


@dataclass(frozen=True)
class PriorConfig:
    """Prior data mixed into the first updates' batches (``conf/train.yaml``, ``prior:``)."""

    data: str                   # a prior-data file (pipeline.pretrain writes <export without .pt>.prior.pt)
    fraction: float             # share of each batch drawn from it at the first update ...
    updates: int                # ... falling linearly to none at this update

    @classmethod
    def from_mapping(cls, node: Mapping[str, Any] | None) -> "PriorConfig | None":
        """None without ``data`` (a config from before the key, or ``prior.data=null``)."""
        return None if not node or node.get("data") is None else from_mapping(cls, node, "prior")


@dataclass(frozen=True)
class LearnerConfig:
    """The learner's view of a run: ``sac``, ``algo`` and a few run-level keys, plus plumbing constants."""

    sac: SACConfig
    algo: AlgoConfig
    obs_dim: int                  # from the environment (rl_env.factory.rl_config(cfg).obs_size)
    realtime: bool
    seed: int
    checkpoint_every_s: float     # of driving time (sim seconds), see train_loop
    rl_rate_hz: float = 10.0      # env steps per second of driving: converts env steps to driving time
    act_dim: int = 2
    prior: PriorConfig | None = None
    # process plumbing: not part of the method, no run needs to change them
    trainer_max_lead: float = 32.0      # updates the trainer may run ahead of utd * env steps
    publish_every_updates: int = 8      # trainer -> SharedWeights
    wait_timeout_s: float = 60.0        # a dead trainer is detected by the orchestrator, which lifts back-pressure
    trainer_hang_s: float = 120.0       # no trainer heartbeat this long -> treated as dead
    metrics_every_updates: int = 100
    log_every_s: float = 10.0
    trainer_join_s: float = 30.0

    @classmethod
    def from_run_config(cls, cfg: Mapping[str, Any], obs_dim: int, **plumbing) -> "LearnerConfig":
        """From a plain train config (``sac``, ``algo``, ``rl.rl_rate_hz``, ``realtime``, ``seed``,
        ``checkpoint_every_min``, ``prior``); ``plumbing`` overrides the constants (tests, benchmarks)."""
        return cls(sac=SACConfig.from_mapping(cfg["sac"]), algo=AlgoConfig.from_mapping(cfg["algo"]), obs_dim=obs_dim,
                   realtime=bool(cfg["realtime"]), seed=int(cfg["seed"]),
                   checkpoint_every_s=60.0 * float(cfg["checkpoint_every_min"]),
                   rl_rate_hz=float(cfg["rl"]["rl_rate_hz"]), prior=PriorConfig.from_mapping(cfg.get("prior")),
                   **plumbing)

    def replace(self, **changes) -> "LearnerConfig":
        """A copy with some fields changed; ``sac``/``algo`` take dicts of their own fields."""
        for key, cls in (("sac", SACConfig), ("algo", AlgoConfig)):
            if isinstance(changes.get(key), dict):
                changes[key] = dataclasses.replace(getattr(self, key), **changes[key])
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)
