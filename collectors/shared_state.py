"""Shared-memory control block between the orchestrator, the acting process and the trainer.

Everything lives in one small file mapped with ``torch.from_file(path, shared=True)`` (in
``/dev/shm`` by default, or e.g. ``run_dir/control.bin``): an instance pickles as its path and
re-maps the same file, so it is shared whatever pickler carries it -- multiprocessing's (spawn
Process args), cloudpickle (TorchRL wraps env factories in ``CloudpickleWrapper``, which would
silently *copy* a ``share_memory_()`` tensor captured in a ``functools.partial``) or plain
pickle -- and a file in the run directory keeps the last counters after a crash. Every
process sees the same numbers without locks:

* each int64 slot has exactly one writer (``env_steps``: the acting env; ``updates``,
  ``train_start``, heartbeats of the trainer: the trainer; flags: the orchestrator), and
  aligned 8-byte loads/stores are atomic on x86-64/aarch64, so ``+= 1`` by the single writer
  and plain reads elsewhere are safe;
* waits are sleep-polls (2 ms by default: few wake-ups that would preempt the trainer when
  both share a core) with a timeout, so a dead peer never deadlocks the other side: a wait
  that times out returns ``False`` and the caller decides.

Back-pressure (simulation default) keeps the on-board ratio ``utd`` updates per env step
(3.2 = 32 Hz of updates / 10 Hz of control). It is measured from the moment the trainer
starts updating (``train_start`` = env_steps then, ``u0`` = updates then: 0, or the resumed
count), so the warm-up (buffer filling before the first update) runs freely:

* acting side, in ``env.step``, blocks while
  ``env_steps - train_start > (updates - u0) / utd + actor_max_lead``;
* trainer side, before each update, blocks while
  ``updates - u0 > utd * (env_steps - train_start) + trainer_max_lead``.

Realtime (the car): ``backpressure = 0``, nothing blocks, the trainer runs as fast as it can and
weights are synced by wall clock.

:class:`SharedWeights` is the trainer -> orchestrator weight mailbox: a shared-memory
TensorDict with a seqlock version (odd while being written), so a reader never gets a torn copy.
"""
from __future__ import annotations

import atexit
import os
import tempfile
import time
import warnings
from pathlib import Path

import torch
from tensordict import TensorDict

from collectors.run_lock import MAIN_GONE_S

# int64 slots
_ENV_STEPS, _UPDATES, _AGENT_ENABLED, _STOP, _BACKPRESSURE, _TRAIN_START, _TRAINER_BEAT_MS, _PUSHED_VERSION, \
    _TRAIN_START_UPDATES, _STEPS_AT_START, _MAIN_BEAT_MS, _N_I64 = range(12)


METRIC_NAMES = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy", "updates_per_s",
                "sample_ms", "update_ms")


class MainProcessGone(RuntimeError):
    """The orchestrator of the run died (e.g. killed): a child process stops instead of running orphaned."""


def _now_ms() -> int:
    return int(time.time() * 1000)


class SharedCounters:
    """Counters and flags shared by orchestrator, acting env and trainer (see module doc)."""

    def __init__(self, path: str | Path | None = None, *, utd: float = 3.2,
                 actor_max_lead: float = 10.0, trainer_max_lead: float = 32.0,
                 backpressure: bool = True, timeout_s: float = 5.0, poll_s: float = 2e-3,
                 warmup_steps: int = 0):
        n = _N_I64 + len(METRIC_NAMES)
        owner_tmp = path is None
        if path is None:
            fd, path = tempfile.mkstemp(prefix="ctrl_", suffix=".bin",
                                        dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
            os.close(fd)
        self.path = str(path)
        Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "wb") as f:  # a fresh, zeroed control block
            f.write(b"\0" * (8 * n))
        if owner_tmp:
            atexit.register(_unlink_quiet, self.path)
        self._map()
        self._i[_AGENT_ENABLED] = 1
        self._i[_BACKPRESSURE] = int(bool(backpressure))
        self._i[_TRAIN_START] = -1
        self.utd = float(utd)
        self.actor_max_lead = float(actor_max_lead)
        self.trainer_max_lead = float(trainer_max_lead)
        self.timeout_s = float(timeout_s)
        self.poll_s = float(poll_s)
        self.warmup_steps = int(warmup_steps)  # before the first update the actor may lead by this
        self._warned = False

    def _map(self) -> None:
        raw = torch.from_file(self.path, shared=True, size=_N_I64 + len(METRIC_NAMES),
                              dtype=torch.int64)
        self._raw = raw
        self._i = raw[:_N_I64]
        self._f = raw[_N_I64:].view(torch.float64)

    def __getstate__(self):
        state = self.__dict__.copy()
        for k in ("_raw", "_i", "_f"):
            state.pop(k, None)
        state["_warned"] = False
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._map()

    # -- plain values ----------------------------------------------------------------------------
    @property
    def env_steps(self) -> int:
        return int(self._i[_ENV_STEPS])

    @property
    def updates(self) -> int:
        return int(self._i[_UPDATES])

    @property
    def agent_enabled(self) -> int:
        return int(self._i[_AGENT_ENABLED])

    @agent_enabled.setter
    def agent_enabled(self, value: int) -> None:
        self._i[_AGENT_ENABLED] = int(bool(value))

    @property
    def stop(self) -> bool:
        return bool(self._i[_STOP])

    def request_stop(self) -> None:
        self._i[_STOP] = 1

    @property
    def backpressure(self) -> bool:
        return bool(self._i[_BACKPRESSURE])

    @backpressure.setter
    def backpressure(self, value: bool) -> None:
        self._i[_BACKPRESSURE] = int(bool(value))

    @property
    def train_start(self) -> int:
        """env_steps when the trainer made its first update (-1 before)."""
        return int(self._i[_TRAIN_START])

    @property
    def trainer_heartbeat_age_s(self) -> float:
        """Seconds since the trainer's last beat (0.0 before its first beat)."""
        beat = int(self._i[_TRAINER_BEAT_MS])
        return 0.0 if beat == 0 else (_now_ms() - beat) / 1000.0

    @property
    def pushed_version(self) -> int:
        """Version of the weights the orchestrator last pushed into the acting policy."""
        return int(self._i[_PUSHED_VERSION])

    def set_pushed_version(self, v: int) -> None:
        self._i[_PUSHED_VERSION] = int(v)

    # -- acting side -----------------------------------------------------------------------------
    def acting_step(self) -> int:
        """Call once per env step, before applying the action (the env's ``step``).

        Waits for the trainer if back-pressure applies, counts the step and returns
        ``agent_enabled`` (0: drive with zero residual, i.e. the base controller only).
        Once the run is stopping (the budget is spent) it holds the acting side until the
        orchestrator shuts it down, so that no transitions are collected past the budget.
        """
        t0 = time.monotonic()
        while self.stop and time.monotonic() - t0 < self.timeout_s:
            time.sleep(10 * self.poll_s)
        self.check_main()
        self.wait_for_trainer()
        self._i[_ENV_STEPS] += 1
        return int(self._i[_AGENT_ENABLED])

    # -- the main process (orchestrator) -> its children ------------------------------------------
    def main_beat(self) -> None:
        """The orchestrator is alive (called every tick)."""
        self._i[_MAIN_BEAT_MS] = _now_ms()

    @property
    def main_gone(self) -> bool:
        """The orchestrator stopped beating (it was killed): its acting and training processes must stop
        too, or they would drive and write into the run directory that a resumed run then uses."""
        beat = int(self._i[_MAIN_BEAT_MS])
        return beat != 0 and (_now_ms() - beat) / 1000.0 > MAIN_GONE_S

    def check_main(self) -> None:
        if self.main_gone:
            raise MainProcessGone(f"the run's main process stopped beating {MAIN_GONE_S:.0f} s ago: it died")

    def actor_lead(self) -> float:
        start = int(self._i[_TRAIN_START])
        if start < 0:  # warm-up: run freely for warmup_steps (from this start on), then wait for the trainer
            warm = int(self._i[_ENV_STEPS]) - int(self._i[_STEPS_AT_START])
            return float(warm - self.warmup_steps) if self.warmup_steps else float("-inf")
        done = int(self._i[_UPDATES]) - int(self._i[_TRAIN_START_UPDATES])
        return (int(self._i[_ENV_STEPS]) - start) - done / self.utd

    def wait_for_trainer(self, max_lead: float | None = None, timeout: float | None = None) -> bool:
        """Acting side: block while env_steps - train_start > (updates - u0) / utd + max_lead.

        Returns True when the step may go ahead, False on timeout (the step then goes ahead
        anyway: a dead or hung trainer must never stop the car).
        """
        lead = self.actor_max_lead if max_lead is None else max_lead
        timeout = self.timeout_s if timeout is None else timeout
        t0 = None
        while self.backpressure and not self.stop and not self.main_gone and self.actor_lead() > lead:
            if t0 is None:
                t0 = time.monotonic()
            elif time.monotonic() - t0 > timeout:
                if not self._warned:
                    warnings.warn(f"acting side waited {timeout:.1f}s for the trainer; going on",
                                  RuntimeWarning, stacklevel=2)
                    self._warned = True
                return False
            time.sleep(self.poll_s)
        return True

    # -- trainer side ----------------------------------------------------------------------------
    def mark_train_start(self) -> None:
        self.trainer_beat()  # beat first: the orchestrator's hang check starts with train_start
        if int(self._i[_TRAIN_START]) < 0:
            self._i[_TRAIN_START_UPDATES] = int(self._i[_UPDATES])  # > 0 when resuming
            self._i[_TRAIN_START] = int(self._i[_ENV_STEPS])

    def add_updates(self, n: int = 1) -> None:
        self._i[_UPDATES] += n
        self._i[_TRAINER_BEAT_MS] = _now_ms()

    def trainer_beat(self) -> None:
        self._i[_TRAINER_BEAT_MS] = _now_ms()

    def trainer_lead(self) -> float:
        start = int(self._i[_TRAIN_START])
        if start < 0:
            return float("-inf")
        done = int(self._i[_UPDATES]) - int(self._i[_TRAIN_START_UPDATES])
        return done - self.utd * (int(self._i[_ENV_STEPS]) - start)

    def wait_for_actor(self, max_lead: float | None = None, timeout: float | None = None) -> bool:
        """Trainer side: block while updates - u0 > utd * (env_steps - train_start) + max_lead.

        Returns True when an update may run, False on timeout or stop (the caller re-checks
        ``stop`` and its own state, then waits again).
        """
        lead = self.trainer_max_lead if max_lead is None else max_lead
        timeout = self.timeout_s if timeout is None else timeout
        t0 = time.monotonic()
        while self.backpressure and self.trainer_lead() > lead:
            if self.stop or self.main_gone or time.monotonic() - t0 > timeout:
                return False
            self.trainer_beat()
            time.sleep(self.poll_s)
        return not self.stop

    # -- metrics (trainer -> orchestrator) -------------------------------------------------------
    def set_metrics(self, **values: float) -> None:
        for k, v in values.items():
            self._f[METRIC_NAMES.index(k)] = float(v)

    def metrics(self) -> dict[str, float]:
        vals = self._f.tolist()
        return dict(zip(METRIC_NAMES, vals))

    def snapshot(self) -> dict[str, int]:
        return {"env_steps": self.env_steps, "updates": self.updates,
                "train_start": self.train_start, "agent_enabled": self.agent_enabled}

    def restore(self, snap: dict[str, int]) -> None:
        """Resume counting from a checkpoint (call before starting the processes); the warm-up of a
        resumed run counts from here (its buffer may hold fewer transitions than the checkpoint's steps:
        a kill before the buffer was written)."""
        self._i[_ENV_STEPS] = int(snap.get("env_steps", 0))
        self._i[_UPDATES] = int(snap.get("updates", 0))
        self._i[_STEPS_AT_START] = int(snap.get("env_steps", 0))

    def __repr__(self) -> str:
        return (f"SharedCounters(env_steps={self.env_steps}, updates={self.updates}, "
                f"agent_enabled={self.agent_enabled}, stop={self.stop}, "
                f"backpressure={self.backpressure}, utd={self.utd})")


def _unlink_quiet(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


class SharedWeights:
    """Trainer -> orchestrator weight mailbox: shared-memory TensorDict + seqlock version."""

    def __init__(self, module: torch.nn.Module):
        self.td = TensorDict.from_module(module).data.clone().share_memory_()
        self._seq = torch.zeros(1, dtype=torch.int64).share_memory_()

    @property
    def version(self) -> int:
        """Number of completed publications."""
        return int(self._seq[0]) // 2

    def publish(self, source: torch.nn.Module | TensorDict) -> int:
        src = TensorDict.from_module(source).data if isinstance(source, torch.nn.Module) else source
        self._seq[0] += 1  # odd: write in progress
        self.td.update_(src)
        self._seq[0] += 1  # even: consistent
        return self.version

    def read(self, out: TensorDict | None = None, retries: int = 100) -> tuple[int, TensorDict]:
        """A consistent copy (version, weights). ``out`` (same structure) is filled in place."""
        for _ in range(retries):
            s0 = int(self._seq[0])
            if s0 % 2:
                time.sleep(1e-4)
                continue
            if out is None:
                out = self.td.clone()
            else:
                out.update_(self.td)
            if int(self._seq[0]) == s0:
                return s0 // 2, out
        raise TimeoutError("SharedWeights.read: writer kept the seqlock busy")


class SemaphoreLedger:
    """The POSIX semaphores (``/dev/shm/sem.mp-*``) multiprocessing creates for a run's shared buffer,
    counters and collector. A normal exit unlinks them (multiprocessing's resource tracker); a SIGKILL
    of the whole process group kills the tracker too, and they stay. The ledger notes the names a run
    created (``record``) in its directory; the next start of that run directory removes those that no
    live process maps (``clean``). Written by hand: multiprocessing has no recovery for them."""

    def __init__(self, run_dir: Path | str):
        self.path = Path(run_dir) / "semaphores.txt"

    @staticmethod
    def present() -> set[str]:
        return {p.name for p in Path("/dev/shm").glob("sem.mp-*")} if Path("/dev/shm").is_dir() else set()

    def record(self, before: set[str]) -> None:
        """Note the semaphores created since ``before`` (a :meth:`present` taken earlier)."""
        new = sorted(self.present() - before)
        if new:
            with open(self.path, "a") as f:
                f.write("".join(name + "\n" for name in new))

    def clean(self) -> int:
        """Unlink the recorded semaphores of earlier starts that no live process maps; returns how many."""
        if not self.path.is_file():
            return 0
        names = set(self.path.read_text().split()) & self.present()
        mapped = set()
        for maps in Path("/proc").glob("[0-9]*/maps"):
            try:
                mapped |= {line.rsplit("/", 1)[-1].strip() for line in maps.read_text().splitlines() if "/sem.mp-" in line}
            except OSError:
                continue
        removed = 0
        for name in names - mapped:
            try:
                os.unlink(Path("/dev/shm") / name)
                removed += 1
            except OSError:
                pass
        self.path.unlink()
        return removed
