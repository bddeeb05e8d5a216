"""Pretraining's acting side: many simulator instances at once, through TorchRL's own parallel collectors.

    collector = make_parallel_collector(env_kwargs, actor, frames_per_batch=200, ray=None)
    for batch in collector:          # one worker's ``frames_per_batch`` frames, in order
        writer.extend(batch)         # collectors.buffer.StreamWriter: each worker's own write chain
        ...                          # updates, then collector.update_policy_weights_(weights)

* ``ray=None`` (the default): ``MultiAsyncCollector``, one process per worker on this machine. Each
  worker runs at most one batch ahead of the learner, which holds the updates-per-step ratio without
  any other back-pressure. Plain multiprocessing is the default because it needs nothing else
  installed, starts in seconds, uses no network and, on one machine, collected 2.3x what a local Ray
  instance did (``benchmarks/pretrain.py``, BENCHMARKS.md).
* ``ray={"address": ...}``: TorchRL's ``RayCollector`` with one ``Collector`` per worker as Ray
  actors, on the cluster at ``address`` (``"auto"``, ``"ray://host:10001"``) or, with ``"local"``, on
  a Ray instance started here and pinned to 127.0.0.1. Ray is an optional extra:
  ``pip install -e .[distributed]``.

The workers' envs are ``collectors.env_factory.make_domain_env`` (a new track and car every episode).
"""
from __future__ import annotations

import copy
from functools import partial
from typing import Any, Mapping

import torch
from torchrl.collectors import Collector, MultiAsyncCollector
from torchrl.envs import ExplorationType

from collectors.acting import stop_collector
from collectors.env_factory import make_domain_env
from envs.world import ConfigError

RAY_INSTALL = "pip install -e .[distributed]"  # the optional extra that brings Ray (pyproject.toml)


def ray_init_config(address: str, num_cpus: int | None) -> dict[str, Any]:
    """``ray.init`` arguments: an existing cluster at ``address``, or (``"local"``) a fresh instance on loopback."""
    if address == "local":
        return {"num_cpus": num_cpus, "_node_ip_address": "127.0.0.1", "include_dashboard": False,
                "log_to_driver": False}
    return {"address": address, "log_to_driver": False}


def make_parallel_collector(env_kwargs: list[dict], policy: torch.nn.Module, frames_per_batch: int, total_frames: int,
                            *, init_random_frames: int = 0, ray: Mapping[str, Any] | None = None):
    """One collector worker per entry of ``env_kwargs`` (the keyword arguments of its ``make_domain_env``),
    each yielding batches of ``frames_per_batch`` frames of its own env, ``total_frames`` in all (RayCollector
    ends at once with TorchRL's "no limit", -1); see the module docstring."""
    policy = copy.deepcopy(policy)  # the learner's module is never shared with the workers
    env_fns = [partial(make_domain_env, **kw) for kw in env_kwargs]
    if ray is None or ray.get("address") is None:
        return MultiAsyncCollector(env_fns, policy, frames_per_batch=frames_per_batch, total_frames=total_frames,
                                   init_random_frames=init_random_frames, exploration_type=ExplorationType.RANDOM,
                                   num_threads=1, num_sub_threads=1, auto_register_policy_transforms=False)
    try:
        import ray as _ray  # noqa: F401 - the extra's presence
        from torchrl.collectors.distributed import RayCollector
    except ImportError:
        raise ConfigError(f"pretrain.ray.address={ray['address']}: Ray is not installed; {RAY_INSTALL}") from None
    started_here = ray["address"] == "local"
    collector = RayCollector(env_fns, policy, frames_per_batch=frames_per_batch, total_frames=total_frames,
                        collector_class=Collector,
                        collector_kwargs={"init_random_frames": init_random_frames},
                        exploration_type=ExplorationType.RANDOM, num_collectors=len(env_fns), sync=False,
                        ray_init_config=ray_init_config(ray["address"], ray.get("num_cpus")),
                        remote_configs={"num_cpus": 1, "memory": 2 * 1024**3})
    collector._started_ray_here = started_here  # close_parallel_collector shuts that instance down again
    return collector


def close_parallel_collector(collector) -> None:
    """Stop the workers whatever state they are in (a failed worker must not keep this process alive): the
    local ones shut down or killed (``collectors.acting.stop_collector``); Ray's actors stopped, and a Ray
    instance this process started (``"local"``) shut down with them (a cluster's stays up)."""
    if isinstance(collector, MultiAsyncCollector):
        stop_collector(collector)
        return
    import ray

    try:
        collector.shutdown(timeout=5.0, shutdown_ray=getattr(collector, "_started_ray_here", False))
    finally:
        if getattr(collector, "_started_ray_here", False) and ray.is_initialized():
            ray.shutdown()
