"""The acting process: TorchRL's asynchronous collector, free-running, writing into the buffer.

    collector = make_collector(env_factory, actor, rb, counters=counters)
    collector.start()                      # the worker now steps the env and rb.extend()s
    push_weights(collector, weights_td)    # = collector.update_policy_weights_(weights_td)
    check_collector(collector)             # raises ActingProcessDied if the worker is gone
    with acting_death_handler(stop_the_car):   # stop_the_car(reason) runs in this process, the
        check_collector(collector)             # moment check_collector finds the worker gone
    stop_collector(collector)

TorchRL 0.14 pieces: ``AsyncCollector`` (= ``MultiAsyncCollector`` with one worker process;
``Collector(..., num_collectors=1, sync=False)`` builds the same), ``replay_buffer=rb`` +
``collector.start()`` (worker loop ``run_free``: collect ``frames_per_batch`` frames, call
``rb.extend`` itself, repeat; the buffer's write transforms therefore run in the worker),
weight sync through the default ``SharedMemWeightSyncScheme`` (``update_policy_weights_``
copies into a shared-memory buffer and the worker's receiver thread applies it), and
``collector.procs[0].is_alive()`` for liveness (a crashed free-running worker is silent).

``env_factory`` is called *in the worker* as ``env_factory(counters=counters, **env_kwargs)``
and must return a TorchRL ``EnvBase`` (e.g. ``GymWrapper(gymnasium_env)``); it must be a
module-level callable (spawn). ``counters`` goes through ``create_env_kwargs`` (a
:class:`~collectors.sync.SharedCounters` is file-backed, so any pickler shares it).
"""
from __future__ import annotations

import contextlib
import copy
import logging
from typing import Any, Callable, Iterator

import torch
from tensordict import TensorDict
from torchrl.collectors import AsyncCollector
from torchrl.envs import EnvBase, ExplorationType

log = logging.getLogger("collectors.acting")


class ActingProcessDied(RuntimeError):
    """The collector's worker process is not alive."""


# Written by hand: TorchRL's collectors have no hook for a dead worker (a free-running one dies
# silently). A worker that drove a car leaves it with its last command; the supervising process must
# command a stop at once, not after the run's shutdown (joining the trainer takes seconds).
_death_handlers: list[Callable[[str], None]] = []


@contextlib.contextmanager
def acting_death_handler(handler: Callable[[str], None]) -> Iterator[None]:
    """Within the block, :func:`check_collector` calls ``handler(reason)`` before it raises."""
    _death_handlers.append(handler)
    try:
        yield
    finally:
        _death_handlers.remove(handler)


def make_collector(env_factory: Callable[..., EnvBase], policy: torch.nn.Module, replay_buffer,
                   frames_per_batch: int = 1, *, counters=None,
                   env_kwargs: dict[str, Any] | None = None, init_random_frames: int | None = None,
                   exploration_type: ExplorationType = ExplorationType.RANDOM,
                   max_frames_per_traj: int | None = None) -> AsyncCollector:
    """An ``AsyncCollector`` (one worker process) writing 1-step transitions into ``replay_buffer``.

    ``policy``: the acting copy of the actor (deep-copied here, so the caller's module is never
    shared with the worker); weights move only through :func:`push_weights`.
    ``init_random_frames``: uniform random actions until the buffer's write count reaches it
    (their missing ``loc``/``scale`` are dropped by the buffer's ``DropKeys`` write step).
    Call ``.start()`` to run free.
    """
    kwargs = dict(env_kwargs or {})
    if counters is not None:
        kwargs["counters"] = counters
    policy = copy.deepcopy(policy)
    collector = AsyncCollector(
        env_factory,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=-1,
        create_env_kwargs=kwargs,
        replay_buffer=replay_buffer,
        init_random_frames=init_random_frames,
        exploration_type=exploration_type,
        max_frames_per_traj=max_frames_per_traj,
        num_sub_threads=1,
        num_threads=1,
        auto_register_policy_transforms=False,
    )
    return collector


def push_weights(collector: AsyncCollector, weights: TensorDict | torch.nn.Module) -> None:
    """``collector.update_policy_weights_(TensorDict.from_module(actor).data)`` (or a weights TD)."""
    if isinstance(weights, torch.nn.Module):
        weights = TensorDict.from_module(weights).data
    collector.update_policy_weights_(weights)


def check_collector(collector: AsyncCollector) -> None:
    """Raise :class:`ActingProcessDied` (with pid and exit code) if the worker is gone, after calling
    the :func:`acting_death_handler` handlers with the same message."""
    for i, p in enumerate(getattr(collector, "procs", None) or []):
        if not p.is_alive():
            reason = (f"acting process (collector worker {i}, pid {p.pid}) is dead, exit code {p.exitcode}"
                      + (f" (signal {-p.exitcode})" if p.exitcode and p.exitcode < 0 else ""))
            for handler in list(_death_handlers):
                try:
                    handler(reason)
                except Exception:  # one failing handler must not keep the others (or the raise) from running
                    log.exception("a handler for the acting process's death failed")
            raise ActingProcessDied(reason)


def acting_policy_state(collector: AsyncCollector) -> dict[str, torch.Tensor]:
    """The worker's current policy parameters, pulled from the worker process.

    ``collector.map_fn("policy.state_dict")`` (a ``cascade_execute`` message, which the worker
    answers between frames while running free) -> one state dict per worker.
    """
    return collector.map_fn("policy.state_dict")[0]


def stop_collector(collector: AsyncCollector, timeout: float = 2.0) -> None:
    """Shut the worker down, or kill it after ``timeout``: once the run stops (``counters.stop``), the
    worker holds in ``acting_step`` so that nothing is collected past the budget, and cannot take
    TorchRL's shutdown message; everything it collected is written by then."""
    try:
        collector.shutdown(timeout=timeout, raise_on_error=False)
    except Exception:  # noqa: BLE001 - a dead worker makes shutdown complain; kill it below
        pass
    for p in getattr(collector, "procs", None) or []:
        if p.is_alive():
            p.kill()
            p.join(2.0)
    # Shut the weight-sync schemes down now: left to their __del__ at interpreter exit, they put
    # into a multiprocessing queue, which starts a feeder thread and hangs the finalising process.
    for scheme in (getattr(collector, "_weight_sync_schemes", None) or {}).values():
        try:
            scheme.shutdown()
        except Exception:  # noqa: BLE001 - best effort at shutdown
            pass
