"""One run per run directory: the lock that a run's main process holds and its acting and training processes
join (no torch: the commands' input checks name its error before anything heavy is imported)."""
from __future__ import annotations

import fcntl
import json
import os
import sys
import time
from pathlib import Path

MAIN_GONE_S = 3.0  # no beat of the main process this long: it died, its acting and training processes stop


class RunDirBusy(RuntimeError):
    """Another live process uses the run directory."""


class RunDirLock:
    """One run per run directory. The main process holds ``run.lock`` exclusively for its life (its
    pid, start time and command in the file); its acting and training processes keep ``children.lock``
    open. The ``flock`` dies with its process, even on SIGKILL, so a dead run's lock is simply taken
    over; a new run also waits (briefly) until orphaned children of a killed main, which stop by
    themselves (``SharedCounters.main_gone``), have let go of ``children.lock``.
    Written by hand: neither TorchRL nor Hydra guards a directory against a second run.
    """

    MAIN, CHILDREN = "run.lock", "children.lock"

    def __init__(self, run_dir: Path | str):
        self.run_dir = Path(run_dir)
        self._f = None

    def acquire(self, children_wait_s: float = 3 * MAIN_GONE_S) -> "RunDirLock":
        path = self.run_dir / self.MAIN
        try:
            f = open(path, "a+")
        except OSError as e:
            raise RunDirBusy(f"cannot lock the run directory {self.run_dir}: {e.strerror}") from None
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read()
            f.close()
            try:
                info = json.loads(holder)
            except ValueError:  # the holder was writing it just then
                info = {}
            raise RunDirBusy(f"the run directory {self.run_dir} is in use by pid {info.get('pid', '?')} "
                             f"({info.get('command', 'another run')}, since {info.get('started', '?')})") from None
        deadline = time.monotonic() + children_wait_s
        while (pids := self.children_pids()) and time.monotonic() < deadline:
            time.sleep(0.2)  # orphans of a killed main stop within MAIN_GONE_S
        if pids:
            f.close()
            raise RunDirBusy(f"the run directory {self.run_dir} is still used by process(es) {pids} of an "
                             "earlier run (orphaned acting or training process): stop them first")
        f.seek(0)
        f.truncate()
        f.write(json.dumps({"pid": os.getpid(), "started": time.strftime("%Y-%m-%d %H:%M:%S"),
                            "command": " ".join(sys.argv)}))
        f.flush()
        self._f = f
        return self

    def children_pids(self) -> list[int]:
        """Live processes that hold the children's lock of this run directory (from /proc)."""
        target = str((self.run_dir / self.CHILDREN).absolute())
        pids = []
        for fd_dir in Path("/proc").glob("[0-9]*/fd"):
            try:
                if any(os.readlink(fd) == target for fd in fd_dir.iterdir()):
                    pids.append(int(fd_dir.parent.name))
            except OSError:  # the process ended meanwhile, or is not ours to look at
                continue
        return [p for p in pids if p != os.getpid()]

    @classmethod
    def join(cls, run_dir: Path | str):
        """In an acting or training process: keep ``children.lock`` open for the life of the process,
        so that a new run sees it (``children_pids``) until it has ended."""
        return open(Path(run_dir) / cls.CHILDREN, "a+")  # keep the reference: open while it lives
