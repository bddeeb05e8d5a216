"""What the orchestrator shows and logs while training: a progress bar over the driving budget and
the run's metrics through a TorchRL logger (CSV by default, TensorBoard optional).

Lap and violation events come from the acting process's ``events.csv``; losses, alpha, entropy
and update rates from the trainer's shared metrics (``collectors.sync.SharedCounters``).
"""
from __future__ import annotations

import csv
import json
import threading
import time
from pathlib import Path

from torchrl.record.loggers import get_logger
from tqdm import tqdm

from pipeline.runs.snapshots import PolicySnapshots
from rl_env.env import CURRICULA_SAVE_STEPS


class TrainingMonitor:
    """Called from the orchestrator's loop (``run_async(on_tick=...)``), at most once per ``period_s``."""

    def __init__(self, run_dir: Path, budget_s: float, driven_before_s: float, logger: str = "csv",
                 period_s: float = 1.0, snapshots: PolicySnapshots | None = None):
        self.run_dir = Path(run_dir)
        self.logger = get_logger(logger, logger_name=str(self.run_dir / "logs"), experiment_name="train")
        self.period_s = period_s
        self.snapshots = snapshots  # pipeline.runs.snapshots.PolicySnapshots: called with the driving time
        self._snapshot_block = -1
        self._next = 0.0
        self._events_read = 0
        self._t0 = time.time()
        self._last = (time.monotonic(), 0, 0)
        # tqdm's default lock is a multiprocessing one: a named POSIX semaphore that a killed run would
        # leave in /dev/shm; one process draws the bar, so a thread lock is all it needs
        tqdm.set_lock(threading.RLock())
        self.bar = tqdm(total=round((budget_s - driven_before_s) / 60.0, 2), initial=0.0, unit="min",
                        desc="driving", bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} min [{elapsed}] {postfix}")
        self._driven0 = driven_before_s
        self.best_lap: float | None = None
        self.laps = 0

    def __call__(self, state) -> None:
        if self.snapshots is not None and self.snapshots.due:
            block = state.counters.env_steps // CURRICULA_SAVE_STEPS
            if block != self._snapshot_block:  # the driving time in curricula.json moves on every block of steps
                self._snapshot_block = block
                curricula = self._curricula()  # read once: the driving time and the curricula of one moment
                self.snapshots(state, curricula.get("driven_s", self._driven0), curricula or None)
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.period_s
        counters = state.counters
        steps, updates = counters.env_steps, counters.updates
        self._log_events(steps)
        m = counters.metrics()
        t_prev, s_prev, u_prev = self._last
        dt = max(now - t_prev, 1e-6)
        env_rate, upd_rate = (steps - s_prev) / dt, (updates - u_prev) / dt
        self._last = (now, steps, updates)
        for key in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
            self.logger.log_scalar(key, float(m[key]), step=steps)
        self.logger.log_scalar("updates_per_s", upd_rate, step=steps)
        self.logger.log_scalar("env_steps_per_s", env_rate, step=steps)
        driven = self._driven()
        self.bar.n = round((driven - self._driven0) / 60.0, 2)
        self.bar.set_postfix_str(f"steps {steps} upd {updates} ({upd_rate:.0f}/s) laps {self.laps} "
                                 f"best {self.best_lap or float('nan'):.2f}s alpha {m['alpha']:.3f}", refresh=False)
        self.bar.refresh()

    def _curricula(self) -> dict:
        """The acting process's curricula.json (its driving time and curricula), {} before its first write."""
        try:
            return json.loads((self.run_dir / "curricula.json").read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return {}

    def _driven(self) -> float:
        return self._curricula().get("driven_s", self._driven0)

    def _log_events(self, steps: int) -> None:
        path = self.run_dir / "events.csv"
        if not path.is_file():
            return
        with open(path) as f:
            rows = list(csv.DictReader(f))
        for row in rows[self._events_read:]:
            step = int(row["env_step"])
            wall = float(row["wall_time"]) - self._t0
            if row["event"] == "lap":
                self.laps += 1
                if row["clean"] == "1":
                    t = float(row["lap_time"])
                    self.best_lap = t if self.best_lap is None else min(self.best_lap, t)
                    self.logger.log_scalar("clean_lap_time", t, step=step)
                    self.logger.log_scalar("clean_lap_time_vs_wall_s", t, step=int(wall))
            elif row["event"] == "violation":
                self.logger.log_scalar("violation", 1.0, step=step)
            self.logger.log_scalar("psi_filter", float(row["psi_filter"]), step=step)
            self.logger.log_scalar("alpha_speed_curriculum", float(row["alpha"]), step=step)
        self._events_read = len(rows)

    def close(self) -> None:
        self.bar.close()
