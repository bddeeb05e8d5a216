"""The residual-RL racing environment of the paper over the ``Car`` port (gymnasium), with its state
machine: on a terminal state the agent is switched off, the recovery controller (the base itself
when it follows the raceline, PP for E2E and FTG) drives back to the raceline without stopping,
and the next ``reset()`` returns once the car is realigned, so collection never pauses and
recovery frames are never RL transitions.

Action (normalised to [-1, 1]^2):
- residual mode: u = u_base + u_RL, delta_RL in [-0.15, 0.15] rad, v_RL in [-0.5, 2] m/s, the latest
  residual added to every 40 Hz base command;
- E2E mode: delta in [-0.42, 0.42] rad, v in [0.5, alpha] with the speed curriculum alpha.
Observation (fixed physical scales, see ``OBS_SCALES``): o_car = [v_x, v_y, yaw rate, d, delta_psi,
delta_base, v_base, delta_RL_prev, v_RL_prev] (E2E drops delta_base and v_base), then J points of the
raceline, the left and the right boundary over the horizon ahead, in the car frame (x, y each).
Size 9 + 6 J = 129 in residual mode (the paper's "5 + 6J" miscounts its own nine car quantities),
7 + 6 J = 127 in E2E mode.
Reward: lambda * progress along the raceline since the last RL step, or -p on a terminal step.
Safety (``conf/safety/``): the heading filter (a terminal when |delta_psi| > psi_filter; off with
``heading_filter=False``) and, optionally, the model-based filter of ``rl_env.safety``, which may replace
the proposed residual before it drives; ``info["stored_action"]`` is the action a transition stores.
A car fault (``envs.car.CarFault``: the car stopped itself, e.g. on stale odometry) ends the episode
truncated, not terminated: it is no learning signal; the next ``reset()`` waits until the car is ready.
"""
from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import gymnasium as gym
import numpy as np

from controllers.base import MAX_SPEED, MAX_STEER, Controller
from envs.car import Car, CarFault
from envs.monitor import RaceMonitor, Tick
from envs.tracks.track import Track
from rl_env.safety import SafetyConfig, SafetyFilter

# Normalisation of o_car: physical scale of each quantity (a value of 1 = this much).
CURRICULA_SAVE_STEPS = 50  # env steps between writes of the curricula file (with the driving time), besides laps and terminals
OBS_SCALES = {"v_x": 10.0, "v_y": 2.0, "yaw_rate": 5.0, "d": 1.0, "dpsi": math.pi / 2,
              "steer_base": MAX_STEER, "speed_base": MAX_SPEED}


@dataclass(frozen=True)
class RLConfig:
    """Every number of the paper's method (its hyperparameter table): the ``rl`` node of ``conf/train.yaml``,
    which holds the values (``rl_env.factory.default_config()``); field names are its keys."""

    mode: str  # or "e2e"
    rl_rate_hz: float  # 10 Hz while training, 15 Hz while deploying
    control_rate_hz: float
    steer_residual: float
    speed_residual: tuple[float, float]
    e2e_steer: float
    e2e_speed_min: float
    e2e_alpha: tuple[float, float]  # speed curriculum range
    e2e_alpha_step: float
    e2e_clean_laps: int  # consecutive laps without a boundary violation per curriculum step
    n_points: int  # J
    horizon: float  # m
    progress_gain: float  # lambda
    penalty: float  # p
    psi_filter: tuple[float, float]
    psi_filter_step: float  # epsilon
    realign_heading: float  # rad: the recovery hands back once |delta_psi| is below this ...
    realign_offset: float  # m: ... and the car is this close to the raceline, inside the track
    recovery_speed_max: float  # m/s: the recovery drives back at most this fast
    max_recovery_time: float  # s without realignment: a simulated car is put back on the line,
    #                                  a real one is stopped with an error (a person has to help)
    # m/s: the recovery commands at most this far below the car's speed, so it brakes firmly but short of the
    # tires' limit, where the load moved off the rear axle spins a turning car (controllers.recovery).
    # The defaults here are the behaviour before the key existed (runs saved then); conf/train.yaml sets it.
    recovery_brake_step: float = math.inf
    recovery_yaw_gain: float = 0.0  # the recovery's yaw-rate feedback (controllers.recovery.YawRateFeedback)

    def __post_init__(self):
        if self.mode not in ("residual", "e2e"):
            raise ValueError(f"unknown RL mode {self.mode!r}; use 'residual' or 'e2e'")

    @property
    def obs_size(self) -> int:
        return (9 if self.mode == "residual" else 7) + 6 * self.n_points


class StepGate(Protocol):
    """Hook of the acting process (``collectors.shared_state.SharedCounters``): back-pressure before
    each RL step, the step count, the agent on/off switch, and the stop once the budget is spent."""

    def acting_step(self) -> int:
        """Block while the trainer lags behind, count the step; 0 when the agent must stay off."""

    def request_stop(self) -> None:
        """The driving budget is spent: the run stops."""


@dataclass
class Curricula:
    """State that persists across episodes (and checkpoints): heading filter and E2E speed limit."""

    psi_filter: float
    alpha: float
    clean_streak: int = 0  # laps in a row without the agent's boundary violation (the E2E speed curriculum's count)
    laps: int = 0
    violations: int = 0
    driven_s: float = 0.0  # driving time so far (RL steps and recoveries), across resumes

    def save(self, path: Path) -> None:
        tmp = Path(path).with_suffix(".tmp")
        tmp.write_text(json.dumps(vars(self)))
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path) -> "Curricula":
        return cls(**json.loads(Path(path).read_text()))


class EventLog:
    """Lap and violation events as CSV rows (written by the acting process, read by the main one)."""

    FIELDS = ("wall_time", "sim_time", "env_step", "event", "lap_time", "clean", "max_speed", "psi_filter", "alpha",
              "scale", "change_steer", "change_speed",  # a safety-filter intervention
              "violations", "filter_stops")  # a lap's boundary violations (by the agent or its recoveries) and filter stops

    def __init__(self, path: Path | None):
        self.path = Path(path) if path else None
        self.fields = self.FIELDS
        if self.path and not self.path.exists():
            with open(self.path, "w", newline="") as f:
                csv.writer(f).writerow(self.FIELDS)
        elif self.path:  # a resumed run's file keeps its own columns (one from before a column was added)
            with open(self.path, newline="") as f:
                self.fields = tuple(next(csv.reader(f), self.FIELDS))

    def write(self, **row) -> None:
        if self.path:
            with open(self.path, "a", newline="") as f:
                csv.writer(f).writerow([row.get(k, "") for k in self.fields])


@dataclass
class StepStats:
    progress: float = 0.0
    violation: bool = False
    heading: bool = False
    laps: list = field(default_factory=list)


class RacingEnv(gym.Env):
    """Residual (or E2E) racing over any ``Car``: simulator or ROS car alike."""

    metadata = {"render_modes": []}

    def __init__(self, car: Car, track: Track, base: Controller | None, recovery: Controller, cfg: RLConfig,
                 events: EventLog | None = None, gate: StepGate | None = None, curricula: Curricula | None = None,
                 curricula_file: Path | None = None, budget_s: float | None = None, frozen: bool = False,
                 heading_filter: bool = True, safety: SafetyFilter | None = None, safety_cfg: SafetyConfig | None = None):
        if cfg.mode == "residual" and base is None:
            raise ValueError("residual mode needs a base controller (controller=pp|map|ftg), or use mode=e2e")
        self.car, self.track, self.base, self.recovery, self.cfg = car, track, base, recovery, cfg
        self.events = events or EventLog(None)
        self.gate = gate
        self.curricula = curricula or Curricula(cfg.psi_filter[0], cfg.e2e_alpha[0])
        self.curricula_file = curricula_file  # written at every change, so a checkpoint can include it
        self.budget_s = budget_s  # driving budget: past it, steps are truncated and the gate asked to stop
        self.frozen = frozen  # a deployment: the curricula stay at their end-of-training values
        self.heading_filter = heading_filter  # safety=none turns the paper's heading filter off
        if (safety is None) != (safety_cfg is None):
            raise ValueError("a safety filter needs its SafetyConfig (and the other way round)")
        self.safety, self.safety_cfg = safety, safety_cfg
        # the filter keeps the heading filter's limit too (safety.heading)
        self._safety_heading = heading_filter and safety_cfg is not None and safety_cfg.heading
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (cfg.obs_size,), np.float32)
        self.env_steps = 0
        self.trace: list[tuple] | None = None  # set to [] to record every tick (deployment figures)
        self._tick_dt = 1.0 / cfg.control_rate_hz
        self._offsets = cfg.horizon / cfg.n_points * np.arange(1, cfg.n_points + 1)
        self._start_clock()

    def _start_clock(self) -> None:
        self.monitor = RaceMonitor(self.car, self.track)
        self._next_tick = self.car.now()  # next 40 Hz base tick
        self._t_step = self.car.now()  # the RL step schedule, kept exact (the car's clock may be quantised)
        self._residual = (0.0, 0.0)  # the latest RL command (residual or E2E action), physical units
        self._base_cmd = (0.0, 0.0)
        self._sent = (0.0, 0.0)  # the command sent last (the safety filter's steering and delayed command)
        self._tick: Tick | None = None
        self._needs_recovery = False
        self._faulted = False  # the last step ended in a car fault: reset() waits for the car

    # --- action and observation -------------------------------------------------------------------
    def command(self, action: np.ndarray) -> tuple[float, float]:
        """Normalised action -> physical residual (residual mode) or command (E2E mode)."""
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        c = self.cfg
        if c.mode == "residual":
            lo, hi = c.speed_residual
            return c.steer_residual * a[0], lo + 0.5 * (a[1] + 1.0) * (hi - lo)
        return c.e2e_steer * a[0], c.e2e_speed_min + 0.5 * (a[1] + 1.0) * (self.curricula.alpha - c.e2e_speed_min)

    def normalise(self, command: tuple[float, float]) -> np.ndarray:
        """The inverse of :meth:`command` (clipped to [-1, 1]): the action that gives this residual (E2E: command)."""
        c = self.cfg
        if c.mode == "residual":
            (steer_max, (lo, hi)) = c.steer_residual, c.speed_residual
        else:
            steer_max, lo, hi = c.e2e_steer, c.e2e_speed_min, self.curricula.alpha
        a = (command[0] / steer_max, 2.0 * (command[1] - lo) / max(hi - lo, 1e-9) - 1.0)
        return np.clip(np.asarray(a, dtype=np.float32), -1.0, 1.0)

    def observation(self, tick: Tick) -> np.ndarray:
        st, c = tick.state, self.cfg
        o = [st.v_x / OBS_SCALES["v_x"], st.v_y / OBS_SCALES["v_y"], st.yaw_rate / OBS_SCALES["yaw_rate"],
             tick.d / OBS_SCALES["d"], tick.dpsi / OBS_SCALES["dpsi"]]
        if c.mode == "residual":
            o += [self._base_cmd[0] / OBS_SCALES["steer_base"], self._base_cmd[1] / OBS_SCALES["speed_base"],
                  self._residual[0] / c.steer_residual, self._residual[1] / max(abs(v) for v in c.speed_residual)]
        else:
            o += [self._residual[0] / c.e2e_steer, self._residual[1] / c.e2e_alpha[1]]
        s = tick.s + self._offsets
        line = self.track.raceline.curve.position(s)
        left, right = self.track.boundaries_at(s)
        pts = np.concatenate([line, left, right])
        cy, sy = math.cos(st.yaw), math.sin(st.yaw)
        dx, dy = pts[:, 0] - st.x, pts[:, 1] - st.y
        local = np.stack([cy * dx + sy * dy, -sy * dx + cy * dy], axis=1) / c.horizon
        return np.concatenate([np.asarray(o), local.ravel()]).astype(np.float32)

    # --- the 40 Hz loop ------------------------------------------------------------------------------
    def _drive_until(self, t_end: float, controller: Controller | None, add_residual: bool, stats: StepStats,
                     speed_cap: float = MAX_SPEED, brake_step: float = math.inf) -> None:
        """Tick the controller at 40 Hz up to ``t_end``, adding the residual to its commands; without a residual
        its speed is capped at ``speed_cap`` and commanded at most ``brake_step`` below the car's speed."""
        while self._next_tick < t_end - 1e-9:
            tick = self._observe(stats)
            if controller is not None:
                self._base_cmd = controller(tick.state, self.car.scan())
            if self.cfg.mode == "e2e" and add_residual:
                cmd = self._residual
            elif add_residual:
                cmd = (self._base_cmd[0] + self._residual[0], self._base_cmd[1] + self._residual[1])
            else:
                cmd = (self._base_cmd[0], max(min(self._base_cmd[1], speed_cap), tick.state.v_x - brake_step))
            self._sent = (min(max(cmd[0], -MAX_STEER), MAX_STEER), min(max(cmd[1], 0.0), MAX_SPEED))
            self.car.send(*self._sent)
            self._next_tick += self._tick_dt
            self.car.advance_to(min(self._next_tick, t_end))
        if self.car.now() < t_end - 1e-9:
            self.car.advance_to(t_end)

    def _observe(self, stats: StepStats) -> Tick:
        prev = self._tick
        tick = self.monitor.update()
        if prev is not None:
            L = self.track.length
            stats.progress += (tick.s - prev.s + 0.5 * L) % L - 0.5 * L
        if self.trace is not None:
            st = tick.state
            self.trace.append((st.t, st.x, st.y, st.v_x, tick.s, tick.d, tick.inside, len(self.monitor.laps.laps)))
        stats.violation |= not tick.inside
        stats.heading |= self.heading_filter and abs(tick.dpsi) > self.curricula.psi_filter
        if tick.lap is not None:
            stats.laps.append(tick.lap)
            self._on_lap(tick)
        self._tick = tick
        return tick

    def _on_lap(self, tick: Tick) -> None:
        """A lap ended: psi_filter widens by epsilon after a successful lap (no violation, no heading-filter
        stop: ``lap.clean``); the E2E speed limit rises after ``e2e_clean_laps`` laps in a row in which the agent
        had no track-boundary violation (the paper's rule, its violation being the state machine's terminal: a
        heading-filter stop does not break that streak, nor does the recovery controller clipping a boundary while
        the agent is switched off, or an agent stopped once a lap would keep its starting speed limit for ever;
        docs/e2e_curriculum.md has the runs). A deployment (``frozen``) changes nothing."""
        cur, c = self.curricula, self.cfg
        lap = tick.lap
        if not self.frozen:
            cur.laps += 1
            if lap.clean:
                cur.psi_filter = min(cur.psi_filter + c.psi_filter_step, c.psi_filter[1])
            cur.clean_streak = cur.clean_streak + 1 if lap.agent_violations == 0 else 0
            if c.mode == "e2e" and cur.clean_streak >= c.e2e_clean_laps:
                cur.alpha = min(cur.alpha + c.e2e_alpha_step, c.e2e_alpha[1])
                cur.clean_streak = 0
        self.events.write(wall_time=time.time(), sim_time=tick.state.t, env_step=self.env_steps, event="lap",
                          lap_time=f"{lap.time:.4f}", clean=int(lap.clean and not lap.standing_start),
                          max_speed=f"{lap.max_speed:.3f}", psi_filter=f"{cur.psi_filter:.4f}", alpha=cur.alpha,
                          violations=lap.violations, filter_stops=lap.filter_stops)
        if self.curricula_file and not self.frozen:
            cur.save(self.curricula_file)

    # --- gymnasium API ---------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode where the car is (after a recovery if the last one ended in a terminal).

        An explicit ``seed`` on a simulated car restarts the world from the start line, seeded:
        that is gymnasium's reproducibility contract; a real car cannot be teleported.
        """
        super().reset(seed=seed)
        if seed is not None and self.car.can_teleport:
            self.car.seed(seed)
            self.car.reset()
            self._start_clock()
            for c in (self.base, self.recovery):
                if c is not None:
                    c.reset()
        stats = StepStats()
        while True:
            if self._faulted:
                self.car.wait_ready()  # raises CarFault if the car stays unusable: the run ends
                self._faulted = False
                # the car stood still for as long as the fault lasted (a battery swap: minutes): no backlog
                # of 40 Hz ticks, and the lap in progress is void (the next one starts standing)
                self.monitor = RaceMonitor(self.car, self.track)
                self._tick = None
                self._next_tick = self._t_step = self.car.now()
            try:
                if self._tick is None:
                    self._observe(stats)
                if self._needs_recovery:
                    self._recover(stats)
                break
            except CarFault as e:
                self._on_fault(e)
        self._needs_recovery = False
        self._residual = (0.0, 0.0)
        return self.observation(self._tick), {"stored_action": np.zeros(2, np.float32)}

    def _recover(self, stats: StepStats) -> None:
        """The recovery controller back to the raceline; the car keeps driving, no transitions."""
        c = self.cfg
        t0, start = self.car.now(), self._tick
        controller = self.recovery
        outside = not start.inside
        while True:
            t_prev = self.car.now()
            self._drive_until(self.car.now() + self._tick_dt, controller, add_residual=False, stats=stats,
                              speed_cap=c.recovery_speed_max, brake_step=c.recovery_brake_step)
            self.curricula.driven_s += self.car.now() - t_prev
            t = self._tick
            if not t.inside and not outside:  # the recovery itself left the track: a crash on a real car
                self.events.write(wall_time=time.time(), sim_time=self.car.now(), env_step=self.env_steps,
                                  event="recovery_violation", psi_filter=f"{self.curricula.psi_filter:.4f}",
                                  alpha=self.curricula.alpha)
            outside = not t.inside
            if t.inside and abs(t.dpsi) < c.realign_heading and abs(t.d) < c.realign_offset:
                return
            if self.budget_s is not None and self.curricula.driven_s >= self.budget_s:
                return  # the battery is over mid-recovery: the next step truncates and stops the run
            if self.car.now() - t0 > c.max_recovery_time:
                self._recovery_failed(start, t)
                return

    def _recovery_failed(self, start: Tick, t: Tick) -> None:
        """A simulated car that could not be driven back is put back on the raceline, standing;
        a real car is stopped and the run ends with an error."""
        msg = (f"recovery did not realign the car within {self.cfg.max_recovery_time:.0f} s "
               f"(from d={start.d:.2f} m, dpsi={start.dpsi:.2f} rad, v_x={start.state.v_x:.1f} m/s "
               f"to d={t.d:.2f} m, dpsi={t.dpsi:.2f} rad)")
        if not self.car.can_teleport:
            self.car.stop()
            raise RuntimeError(msg + ": the car was stopped")
        x, y, yaw, _ = self.track.raceline.curve.at(t.s)
        self.car.place((x, y, yaw), speed=0.0)
        for ctrl in (self.base, self.recovery):
            if ctrl is not None:
                ctrl.reset()
        self._observe(StepStats())
        self.events.write(wall_time=time.time(), sim_time=self.car.now(), env_step=self.env_steps, event="replaced",
                          psi_filter=f"{self.curricula.psi_filter:.4f}", alpha=self.curricula.alpha)

    def _on_fault(self, e: CarFault) -> None:
        """The car stopped itself: note it; the episode ends truncated and reset() waits for the car."""
        self._faulted = True
        self.events.write(wall_time=time.time(), sim_time=self.car.now(), env_step=self.env_steps, event="fault",
                          psi_filter=f"{self.curricula.psi_filter:.4f}", alpha=self.curricula.alpha)

    def step(self, action):
        enabled = bool(self.gate.acting_step()) if self.gate is not None else True
        stored = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
        self._residual = self.command(action) if enabled else (0.0, 0.0)
        decision = None
        if enabled and self.safety is not None:
            st = self._tick.state  # the estimate, as old as the car's odometry: the filter drives it to now
            limit = self.curricula.psi_filter - self.safety_cfg.heading_margin if self._safety_heading else math.inf
            decision = self.safety.filter(st, self._residual, self._sent, age=self.car.now() - st.t, heading_limit=limit)
            if decision.intervened:
                self._residual = decision.residual
                self.events.write(wall_time=time.time(), sim_time=self.car.now(), env_step=self.env_steps,
                                  event="safety", psi_filter=f"{self.curricula.psi_filter:.4f}",
                                  alpha=self.curricula.alpha,
                                  scale=decision.label,
                                  change_steer=f"{decision.change[0]:.4f}", change_speed=f"{decision.change[1]:.4f}")
                if self.safety_cfg.action == "executed":
                    stored = self.normalise(self._residual)
        if self.cfg.mode == "residual":
            controller, add = self.base, True
        elif enabled:
            controller, add = None, True  # E2E: the action is the command
        else:
            controller, add = self.recovery, False  # agent switched off: the recovery controller drives
        stats = StepStats()
        t_start = self.car.now()
        if self.car.now() > self._t_step + self._tick_dt:  # a recovery drove on: restart the schedule
            self._t_step = self.car.now()
        self._t_step += 1.0 / self.cfg.rl_rate_hz
        try:
            self._drive_until(self._t_step, controller, add_residual=add, stats=stats)
            if self._tick.state.t < self.car.now():  # RL steps between base ticks (15 Hz): observe now
                self._observe(stats)
        except CarFault as e:
            self._on_fault(e)
        self.env_steps += 1
        self.curricula.driven_s += self.car.now() - t_start
        terminated = stats.violation or stats.heading
        cur = self.curricula
        if stats.violation:
            self.monitor.laps.agent_violation()
            if not self.frozen:
                cur.violations += 1
                cur.psi_filter = max(cur.psi_filter - self.cfg.psi_filter_step, self.cfg.psi_filter[0])
            self.events.write(wall_time=time.time(), sim_time=self.car.now(), env_step=self.env_steps, event="violation",
                              psi_filter=f"{cur.psi_filter:.4f}", alpha=cur.alpha)
            if self.curricula_file and not self.frozen:
                cur.save(self.curricula_file)
        elif stats.heading:  # the heading filter stopped the agent: the lap is not clean, a recovery follows
            self.monitor.laps.filter_stop()
            self.events.write(wall_time=time.time(), sim_time=self.car.now(), env_step=self.env_steps, event="filter",
                              psi_filter=f"{cur.psi_filter:.4f}", alpha=cur.alpha)
        reward = -self.cfg.penalty if terminated else self.cfg.progress_gain * stats.progress
        intervened = decision is not None and decision.intervened
        if intervened and not terminated:  # a terminal keeps exactly -p (HDRA finds terminals by it)
            reward -= self.safety_cfg.penalty
        self._needs_recovery = terminated or self._faulted
        over_budget = self.budget_s is not None and self.curricula.driven_s >= self.budget_s
        truncated = over_budget or self._faulted
        if self.curricula_file and not self.frozen and (truncated or self.env_steps % CURRICULA_SAVE_STEPS == 0):
            cur.save(self.curricula_file)
        if over_budget and self.gate is not None:
            self.gate.request_stop()
        info = {"car_fault": self._faulted, "violation": stats.violation,
                "heading_filter": stats.heading and not stats.violation,
                "laps": len(stats.laps), "psi_filter": cur.psi_filter, "alpha": cur.alpha, "agent": enabled,
                "safety": intervened, "stored_action": stored}
        return self.observation(self._tick), float(reward), bool(terminated), bool(truncated), info
