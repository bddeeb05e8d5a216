"""The acting side's environment: the racing env of a run's config, wrapped for TorchRL.

Module-level so that it pickles into the collector's worker process (spawn start method).
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import sys
from pathlib import Path
from typing import Any, Mapping

import torch
from torchrl.data import Unbounded
from torchrl.envs import GymWrapper, default_info_dict_reader

from collectors.buffer import STORED_ACTION, STREAM
from collectors.run_lock import RunDirLock
from rl_env.env import Curricula
from rl_env.factory import make_rl_env

log = logging.getLogger("collectors.env_factory")
_RUN_DIR_HOLD = None  # the acting process's handle on its run directory (RunDirLock.join)


def make_env(counters=None, *, cfg: Mapping[str, Any], seed: int = 0, run_dir: str | Path | None = None,
             budget_s: float | None = None):
    """TorchRL env (GymWrapper over ``envs.rl_env.RacingEnv``) for a plain-dict train config.

    ``counters`` (``collectors.sync.SharedCounters``) gate every step: back-pressure and the agent
    switch. With ``run_dir``, lap events go to ``events.csv`` and the curricula to ``curricula.json``
    there (read back on resume). ``budget_s``: total driving time after which the env asks to stop.
    """
    torch.set_num_threads(1)
    events = curricula_file = curricula = None
    if run_dir is not None:
        run_dir = Path(run_dir)
        log_to(run_dir / "acting.log")
        global _RUN_DIR_HOLD
        _RUN_DIR_HOLD = RunDirLock.join(run_dir)  # a new run of this directory waits for this process
        events, curricula_file = run_dir / "events.csv", run_dir / "curricula.json"
        if curricula_file.is_file():
            curricula = Curricula.load(curricula_file)
    env = make_rl_env(cfg, seed=seed, events=events, gate=counters, curricula=curricula, curricula_file=curricula_file,
                      budget_s=budget_s)
    log.info("acting on %s: %s mode, base %s, recovery %s, %s", type(env.car).__name__, env.cfg.mode,
             type(env.base).__name__ if env.base else "none", type(env.recovery).__name__, env.track.name)
    if counters is not None:  # a real car stops itself as soon as the run ends (a simulator ignores this)
        env.car.halt_when(lambda: real_car_halt_reason(counters))
    wrapped = GymWrapper(env, device="cpu")
    if env.safety is not None:  # the executed action, for the buffer's StoredAction step
        wrapped.set_info_dict_reader(default_info_dict_reader([STORED_ACTION], spec=[Unbounded((2,), dtype=torch.float32)]))
    return wrapped


def make_domain_env(*, cfg: Mapping[str, Any], tracks: list[dict], ranges: Mapping[str, Any], episode_s: float,
                    seed: int, stream: int):
    """TorchRL env for pretraining (a collector worker's): ``rl_env.domains.DomainRandomisedEnv`` under
    ``GymWrapper``, its ``stream`` number in every transition (``("next", "stream")``)."""
    from rl_env.domains import DomainRandomisedEnv, DomainRanges

    torch.set_num_threads(1)
    env = DomainRandomisedEnv(cfg, tracks, DomainRanges.from_mapping(ranges), episode_s, seed=seed, stream=stream)
    wrapped = GymWrapper(env, device="cpu")
    wrapped.set_info_dict_reader(default_info_dict_reader([STREAM], spec=[Unbounded((), dtype=torch.int64)]))
    return wrapped


def real_car_halt_reason(counters) -> str | None:
    """Why a real car must stop now, or None: the run is stopping (budget spent, Ctrl-C, an error), its
    main process died, or the trainer died (the orchestrator disabled the agent). A simulated run drives on with the base
    controller after a trainer death; a real car stops and the run ends (a person has to look)."""
    if counters.agent_enabled == 0:
        counters.request_stop()
        return "the training process died (agent disabled)"
    if counters.stop:
        return "the run is stopping"
    if counters.main_gone:
        return "the run's main process died"
    return None


def log_to(path: Path) -> None:
    """In a spawned worker (the acting process), log INFO and above to ``path`` and stderr.

    A spawned process starts without the entry point's logging, so its warnings (car faults,
    watchdog stops, a failed recovery) would reach only the terminal, and none of the run's files.
    """
    root = logging.getLogger()
    if mp.current_process().name == "MainProcess" or any(isinstance(h, logging.FileHandler) for h in root.handlers):
        return
    fmt = logging.Formatter("[%(asctime)s][%(process)d][%(name)s][%(levelname)s] - %(message)s")
    for handler in (logging.FileHandler(path), logging.StreamHandler(sys.stderr)):
        handler.setFormatter(fmt)
        root.addHandler(handler)
    root.setLevel(logging.INFO)
