"""Model-based predictive safety filter between the RL policy and the car.

What: at each RL step, from the car's *state estimate*, the simulator's single-track Pacejka model
(``envs.sim.dynamics``, with the filter's own nominal vehicle and tire parameters) predicts ``horizon``
seconds of driving at the 40 Hz controller rate: for the first ``step_s`` (one RL step) the proposed
action, then a fallback policy (residual mode: the base controller plus the ``backup`` residual, in a run the
slowest speed residual, -0.5 m/s: braking helps wherever the base alone would leave; E2E mode, ``base=None``: the
``fallback`` controller with its speed capped at :func:`fallback_speed`: no faster than the car drives, at
most ``FALLBACK_SPEED``: it never speeds a slow car up). An action is safe iff the rear-axle
centre keeps at least ``margin`` to both boundaries at every predicted tick. The proposed residual (E2E: the
command) is tried scaled by each of ``scales`` in order (1.0 = unchanged), with ``hold`` (residual mode) then its
steering scaled by each with the ``backup`` speed residual, predicted held over the horizon (braking on the car's own
line); the first safe one is applied. If none is, the fallback is: the ``backup`` residual (with ``last_resort="longest"``
predicted too, and replaced by the braking candidate -- the proposal's steering scaled by one of ``scales`` with the
backup's speed residual, held -- that keeps the margin for more ticks, if one does) or, in E2E mode, the fallback
controller (``Decision.command``: its speed-capped command at this state), itself predicted: where that leaves the
track it brakes to ``FALLBACK_MIN_SPEED`` instead (a car turned towards a wall at 4 m/s turns tighter at 1 m/s).
Compute is bounded: past ``budget_s`` (wall time on a car; the thread's CPU time in a simulation, whose results
must not depend on the machine's load) without a safe candidate the fallback is used (``timed_out``; checked before
each candidate, whose rollout is one compiled call of at most ``horizon`` / ``dt`` ticks, ~0.1 ms; E2E's fallback
then brakes to 1 m/s unpredicted); a numerical failure (non-finite state or prediction) falls back too
(``errors``). A step never raises.

The rollout is compiled (numba, :func:`_rollout`): the single-track model's RK4 step, the controllers' own pursuit
law (``controllers.pure_pursuit.pursuit_command``, the function PP and MAP call at 40 Hz, started from their state
``_s`` and ``_steer``, which it leaves untouched) and the margin check. In Python a tick cost ~100 us and a rollout
~5 ms, past the 5 ms budget on a slower CPU (an AVX2 EPYC here: 212 of 300 steps timed out).

The margin check is a raceline projection (numba, with the previous tick's s as hint) against a table of
the clearance along each raceline knot's normal (:func:`clearance`): a point judged safe lies on a raceline
normal that keeps ``margin`` to every boundary point up to it (to 1 cm, interpolated between the 5 cm
knots); on the built-in tracks it is never optimistic and at most ~3 cm too cautious.

Assumptions: the estimate is taken as the true state (its noise is not propagated); the steering angle is
``last_command`` (the command sent last: the servo has had an RL step to reach it) if given, else the
base's command at this state (0 in E2E mode); a command acts ``delay`` later (the car's actuation delay,
20 ms in the simulator), the one acting before is the last command (without one: the base's; E2E: the
current steering and speed); an estimate ``age`` seconds old (a real car's odometry) is first driven forward
that long on the last command; the controllers follow the raceline and need no scan (PP, MAP: the model predicts
no LiDAR, so not FTG; the rollout knows the pursuit law of PP and MAP only). The model is nominal: a simulator
or a car with other grip (``randomize_mu``), delay or unmodelled effects drives differently, and ``margin`` has
to cover that (10 % less grip moves the predicted rear axle by ~15 cm (p90) over 0.8 s; the estimate's noise by
~3 cm).

What it cannot catch: a violation after the horizon (a residual that leaves the car sliding or too fast for
a corner, so that even the fallback leaves the track just after the horizon: in the safety sweep every violation
left in training followed about a second of fallbacks, and those in ``benchmarks.safety`` are of this kind), a
boundary cut between two ticks (up to v * 25 ms of path), a mismatch of model and car beyond the margin (10 % less
grip and 20 ms more delay kept 70 % of the violations away, against 92 % on the nominal car); and the last
resort drives even where it is predicted unsafe (the residual fallback, or with ``last_resort="longest"`` the
braking candidate kept longest; E2E's braking to 1 m/s, unchecked). Where the car is within ``margin`` of a
boundary no candidate is safe and the fallback drives; a base that itself passes that close (the shipped MAP does
not on the built-in tracks; MAP with the default ``PursuitParams`` does at two places of the C-track) is braked
there. It is a filter, not a guarantee.

In a run (``safety=model``, ``conf/safety/model.yaml``; :class:`SafetyConfig`) it acts on every RL step of
``rl_env.env.RacingEnv`` on top of the paper's heading filter; an intervention is a ``safety`` event in
events.csv with the change, and the transition stores the proposed action with ``penalty`` off its reward
(``action: proposed``, the default: the critic learns that a proposal the filter cuts pays less) or the executed one
(``action: executed``: the policy never learns of the cut and leans on the filter, slower in deployment). With
``heading`` (default ``true``) a safe prediction also keeps the heading filter's limit psi_filter
(the heading error at the estimate's pose, against the raceline's heading), so that the filter turns the agent back
before the heading filter stops it: such a stop hands the car to the recovery controller, whose drive back from a
fast, turned car is where E2E's crashes were (the C-track's tip, in the safety sweep).
"""
from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial import cKDTree

from controllers.base import MAX_SPEED, MAX_STEER, Controller
from controllers.pure_pursuit import WINDOW, PursuitBase, pursuit_command
from envs.car import CarState
from envs.sim.dynamics import DELTA, PSI, X, Y, integrate
from envs.sim.vehicle import TireParams, VehicleParams, param_vector
from envs.tracks.curve import curve_at, project_near
from envs.tracks.track import Track

FALLBACK_SPEED = 3.0  # m/s: the E2E fallback controller's speed cap (it brakes to this)
FALLBACK_MIN_SPEED = 1.0  # m/s: ... and it may drive a standing or crawling car this fast (E2E's first speed limit)


def fallback_speed(v_x: float) -> float:
    """The E2E fallback's speed cap at a car speed ``v_x``: the car's own speed within [1, 3] m/s (a fallback that
    sped a slow E2E car up to 3 m/s drove it off the track in a sweep, where the policy crawled at 1 m/s)."""
    return min(FALLBACK_SPEED, max(v_x, FALLBACK_MIN_SPEED))
MAX_AGE = 0.1  # s: an estimate older than this is predicted from as if it were this old (the car stops on stale odometry)
SAFETY_MODES = ("none", "heading", "model")  # conf/safety/: no guard, the paper's heading filter, + this filter
STORED_ACTIONS = ("executed", "proposed")
LAST_RESORTS = ("backup", "longest")  # residual mode, where no candidate is safe: the fallback | the longest-kept one
PREDICTION_ERRORS = (ValueError, FloatingPointError, ZeroDivisionError)  # a non-finite state or prediction


@dataclass(frozen=True)
class SafetyConfig:
    """The ``safety`` node of a config with ``name: model`` (``conf/safety/model.yaml`` holds the values)."""

    name: str
    horizon: float  # s predicted
    margin: float  # m the rear axle keeps to both boundaries
    scales: tuple[float, ...]  # residual scales tried, in order
    budget_ms: float  # compute per RL step; past it the fallback drives
    delay: float  # s: the actuation delay the model assumes
    action: str  # executed | proposed: the action a transition stores
    penalty: float  # subtracted from the reward of a non-terminal step the filter changed
    heading: bool  # a safe prediction also keeps the heading filter's limit, so the heading filter's stop
    # (and the recovery after it) is avoided, not waited for (conf/safety/model.yaml says why)
    heading_margin: float = 0.0  # rad the predicted heading error keeps inside that limit
    hold: bool = False  # residual mode: before the fallback, try the proposal's steering with the backup's braking,
    # held over the horizon (conf/safety/model.yaml says when it helps)
    last_resort: str = "backup"  # residual mode, where no candidate is safe: backup (the fallback, unchecked) |
    # longest (of the braking candidates and the fallback, the one predicted to keep the margin longest)


@dataclass(frozen=True)
class Decision:
    """What the filter applies for one RL step."""

    command_scale: float | None  # the scale of the proposed residual applied; None: the fallback
    residual: tuple[float, float]  # residual (E2E: command) to apply [rad, m/s]
    intervened: bool  # the applied residual differs from the proposed one (a fallback to a proposed 0 is none)
    fallback: bool
    timed_out: bool  # the compute budget ran out before a safe candidate was found
    change: tuple[float, float]  # |delta steer|, |delta speed| between the proposed and the applied residual
    command: tuple[float, float] | None = None  # E2E fallback: the fallback controller's command at this state
    held: bool = False  # residual mode: the steering residual scaled by command_scale and the backup's speed
    # residual, predicted held over the horizon
    longest: bool = False  # no candidate was safe and this braking one (held, not the fallback) was predicted to keep
    # the margin longest (``last_resort=longest``); ``fallback`` is then true too

    @property
    def label(self) -> str | float:
        """What events.csv's ``scale`` column says: timeout, fallback, held_<scale>, longest_held_<scale> or the scale."""
        if self.fallback and not self.longest:
            return "timeout" if self.timed_out else "fallback"
        name = f"held_{self.command_scale:g}" if self.held else self.command_scale
        return f"longest_{name}" if self.longest else name


def clearance(track: Track, margin: float, step: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """How far left (> 0) and right (< 0) of each raceline knot (the last repeats the first) a point on the
    raceline normal keeps ``margin`` (at least ``step``) to every boundary point, to ``step``.

    Measured along each normal against the boundaries resampled at ``step``: the offsets of the boundary
    points abeam the raceline (``Track.boundaries_at``) are off by up to 0.4 m on the built-in tracks, where
    the raceline crosses the track at an angle, and a tight corner's inner wall can lie beyond the raceline's
    centre of curvature, where no normal meets it.
    """
    margin = max(margin, step)
    walls = []
    for poly in (track.left, track.right):
        a, b = poly, np.roll(poly, -1, axis=0)
        n = np.maximum(np.ceil(np.hypot(*(b - a).T) / step), 1).astype(int)
        u = np.concatenate([np.arange(k) / k for k in n])
        i = np.repeat(np.arange(len(a)), n)
        walls.append(a[i] + u[:, None] * (b - a)[i])
    tree = cKDTree(np.vstack(walls))
    curve = track.raceline.curve
    pos, nrm = curve.position(curve.s_knots), curve.normal(curve.s_knots)
    t = np.arange(0.0, float(np.max(track.w_left + track.w_right)) + margin + step, step)
    out = []
    for sign in (1.0, -1.0):
        dist, _ = tree.query((pos[:, None, :] + sign * t[None, :, None] * nrm[:, None, :]).reshape(-1, 2))
        close = dist.reshape(len(pos), len(t)) < margin
        first = np.where(close.any(axis=1), close.argmax(axis=1), len(t))  # the first sample too close
        out.append(sign * t[np.maximum(first - 1, 0)])
    return out[0], out[1]


class SafetyFilter:
    """Checks a proposed residual (E2E: command) by predicting the rear axle's margin to the boundaries.

    ``fallback`` drives in E2E mode (``base=None``) only; ``delay`` is the car's actuation delay [s]. Counters:
    ``steps`` (calls), ``interventions``, ``fallbacks``, ``timeouts``, ``errors`` (numerical failures).
    """

    def __init__(self, track: Track, vehicle: VehicleParams, tires: TireParams, base: Controller | None, fallback: Controller,
                 horizon: float = 1.2, margin: float = 0.1, step_s: float = 0.1, dt: float = 0.025,
                 scales: tuple[float, ...] = (1.0, 0.5, 0.25, 0.0), budget_s: float = 0.005, delay: float = 0.02,
                 rear_axle_offset: float | None = None, backup: tuple[float, float] = (0.0, 0.0),
                 clock: Callable[[], float] = time.perf_counter, hold: bool = False, last_resort: str = "backup"):
        for c in (base, fallback):
            if c is not None and not c.uses_raceline:
                raise ValueError(f"{type(c).__name__} drives on the LiDAR, which the safety filter cannot predict")
            if c is not None and not isinstance(c, PursuitBase):
                raise ValueError(f"{type(c).__name__}: the safety filter predicts the pursuit controllers (PP, MAP) only")
        self.curve = track.raceline.curve
        self.base, self.fallback = base, fallback
        self.backup = (float(backup[0]), float(backup[1]))  # residual mode: the residual of the fallback (the base + it)
        self.hold = hold and base is not None  # residual mode only: E2E's fallback is a controller, not a residual
        if last_resort not in LAST_RESORTS:
            raise ValueError(f"last_resort={last_resort!r}: must be one of {', '.join(LAST_RESORTS)}")
        self.longest = last_resort == "longest" and base is not None  # residual mode only, like hold
        self.p = param_vector(vehicle, tires)
        self.l_r = vehicle.l_r
        # the estimate's pose is at ``rear_axle_offset`` ahead of the rear axle (a real car's odometry frame),
        # the model's at the centre of gravity, l_r ahead of it
        self.cg_ahead = 0.0 if rear_axle_offset is None else vehicle.l_r - rear_axle_offset
        self.dt, self.scales, self.budget_s = dt, tuple(scales), budget_s
        self.clock = clock  # the budget's clock: wall time on a car; the thread's CPU time in a simulation, where
        # another process preempting this one (a loaded machine) is not the car's compute
        self.delay = min(max(delay, 0.0), dt)  # actuation delay: a tick's command acts this much later
        self.n_ticks = max(int(round(horizon / dt)), 1)
        self.n_step = max(int(round(step_s / dt)), 1)
        self._left, self._right = clearance(track, margin)
        x0, y0, yaw0, _ = self.curve.at(0.0)
        # load the compiled kernels now, not within a step's budget: the rollout (with the controller) and the fallback
        self.predict(CarState(0.0, x0, y0, yaw0, 1.0, 0.0, 0.0), (0.0, 0.0))
        if fallback is not None:
            copy.copy(fallback)(CarState(0.0, x0, y0, yaw0, 1.0, 0.0, 0.0))
        self.steps = self.interventions = self.fallbacks = self.timeouts = self.errors = 0

    def inside(self, x: float, y: float, s_hint: float | None = None) -> tuple[bool, float]:
        """Whether (x, y) is at least ``margin`` inside both boundaries, and its raceline s (the next hint)."""
        c = self.curve
        ok, s = _inside(c.coef, c.s_knots, c.points, c.spacing, c.length, self._left, self._right, x, y,
                        -1.0 if s_hint is None else s_hint)
        if ok < 0:
            raise FloatingPointError(f"non-finite predicted position ({x}, {y})")
        return ok == 1, s

    def predict(self, state: CarState, residual: tuple[float, float], last_command: tuple[float, float] | None = None,
                age: float = 0.0, fallback_cap: float | None = None, heading_limit: float = math.inf,
                backup: tuple[float, float] | None = None) -> tuple[np.ndarray, bool]:
        """Rear-axle positions (n_ticks, 2) of the predicted ticks and whether all keep the margin (the
        prediction stops at the first one that does not). ``age``: how old the estimate is (a real car's
        odometry: 5-20 ms); with ``last_command`` the car is first driven that long on it; ``fallback_cap``: the
        E2E fallback's speed cap (default :func:`fallback_speed` of the car's speed); ``heading_limit``: a limit on
        |heading - raceline heading| [rad] (the heading filter's) that a safe prediction keeps too; ``backup``: the
        residual after the first RL step (default: the filter's ``backup``). Raises FloatingPointError on a
        non-finite state or prediction."""
        backup = self.backup if backup is None else backup
        ctrl = self.base if self.base is not None else self.fallback
        x = np.array([state.x + self.cg_ahead * math.cos(state.yaw), state.y + self.cg_ahead * math.sin(state.yaw),
                      state.yaw, state.v_x, state.v_y, state.yaw_rate, 0.0])
        first = np.array([state.x, state.y, state.yaw, state.v_x, state.v_y, state.yaw_rate])
        age = min(max(age, 0.0), MAX_AGE)
        if last_command is not None and age > 0.0:
            x[DELTA] = last_command[0]
            n = max(int(math.ceil(age / self.dt)), 1)
            integrate(x, *last_command, self.p, age / n, n)
            first = x[:6].copy()
        c = self.curve
        rear = np.empty((self.n_ticks, 2))
        status, count = _rollout(
            x, first, self.p, self.l_r, self.dt, self.delay, self.n_ticks, self.n_step, float(residual[0]),
            float(residual[1]), self.base is not None, float(backup[0]), float(backup[1]),
            fallback_speed(state.v_x) if fallback_cap is None else fallback_cap,
            last_command is not None, *(last_command if last_command is not None else (0.0, 0.0)), *ctrl.kernel_args,
            -1.0 if ctrl._s is None else ctrl._s, ctrl._steer,
            c.coef, c.s_knots, c.points, c.spacing, c.length, self._left, self._right, heading_limit, self.cg_ahead,
            rear)
        if status < 0:
            raise FloatingPointError(f"non-finite state or prediction from {state}")
        return rear[:count], status == 1

    def filter(self, state: CarState, residual: tuple[float, float],
               last_command: tuple[float, float] | None = None, age: float = 0.0,
               heading_limit: float = math.inf) -> Decision:
        """The residual (E2E: command) to apply for the next RL step; see the module docstring."""
        deadline = self.clock() + self.budget_s
        self.steps += 1
        proposed = (float(residual[0]), float(residual[1]))
        timed_out = False
        kept: dict[tuple[float, float], int] = {}  # held candidates tried: ticks predicted to keep the margin
        try:
            for r, scale, held in self._candidates(proposed):
                if self.clock() >= deadline:  # checked between rollouts: one is bounded (n_ticks) and takes ~0.1 ms
                    timed_out = True
                    break
                rear, safe = self.predict(state, r, last_command, age, heading_limit=heading_limit,
                                          backup=r if held else None)
                if safe:
                    return self._decide(proposed, r, scale, False, held=held)
                if held:
                    kept[r] = len(rear)
            if self.longest and not timed_out:
                d, timed_out = self._longest(state, proposed, last_command, age, deadline, heading_limit, kept)
                if d is not None:
                    return d
        except PREDICTION_ERRORS:  # non-finite state or prediction
            self.errors += 1
        command = None
        if self.base is None:
            command = (0.0, 0.0)  # a non-finite estimate: stop
            if state.is_finite():
                command = self._e2e_fallback(state, last_command, age, deadline, heading_limit)
        return self._decide(proposed, command or self.backup, None, timed_out, command)

    def _candidates(self, proposed: tuple[float, float]) -> list[tuple[tuple[float, float], float, bool]]:
        """(residual, scale, held) in the order tried: the proposal scaled by each of ``scales`` (the backup after
        one step); with ``hold`` then its steering scaled by each with the backup's speed residual, held over the
        whole horizon (braking on the car's own line). Without those, a car held off the raceline at top speed by
        the steering residual got the base's steering back in one step when the first kind failed (the fallback
        phase of each of them), and spun (gen_s13_450m: docs/generalist.md)."""
        out = [((k * proposed[0], k * proposed[1]), k, False) for k in self.scales]
        if self.hold:
            out += [(r, k, True) for r, k in self._braking(proposed)]
        return out

    def _braking(self, proposed: tuple[float, float]) -> list[tuple[tuple[float, float], float]]:
        """(residual, scale) of the braking candidates, held over the horizon: the proposal's steering scaled by each
        of ``scales`` with the backup's speed residual; not the backup itself (the fallback)."""
        out = []
        for k in self.scales:
            r = (k * proposed[0], self.backup[1])
            if r != self.backup:
                out.append((r, k))
        return out

    def _longest(self, state: CarState, proposed: tuple[float, float], last_command: tuple[float, float] | None,
                 age: float, deadline: float, heading_limit: float,
                 kept: dict[tuple[float, float], int]) -> tuple[Decision | None, bool]:
        """``last_resort=longest``, where no candidate is safe: of the braking candidates (the proposal's steering
        scaled by each of ``scales`` with the backup's speed residual, held over the horizon; those ``kept`` were
        tried already) and the fallback, the one predicted to keep the margin for the most ticks, as a Decision
        (None for the fallback: it wins ties), and whether the budget ran out first (then the fallback drives).
        Braking ones only: a proposal that also speeds the car up was applied into the C-track's tightest corner on
        TPU tires, lap after lap."""
        best, ticks, scale = self.backup, -1, None
        for r, k in self._braking(proposed):
            if r not in kept:
                if self.clock() >= deadline:
                    return None, True
                kept[r] = len(self.predict(state, r, last_command, age, heading_limit=heading_limit, backup=r)[0])
            if kept[r] > ticks:
                best, ticks, scale = r, kept[r], k
        if scale is None:
            return None, False
        if self.clock() >= deadline:
            return None, True
        rear, safe = self.predict(state, self.backup, last_command, age, heading_limit=heading_limit)
        if safe or len(rear) >= ticks:
            return None, False
        return self._decide(proposed, best, scale, False, held=True, longest=True), False

    def _e2e_fallback(self, state: CarState, last_command: tuple[float, float] | None, age: float,
                      deadline: float, heading_limit: float = math.inf) -> tuple[float, float]:
        """The E2E fallback's command: the fallback controller at its usual cap (:func:`fallback_speed`) if that
        is predicted to keep the margin, else (or without the budget or a finite prediction to tell) braking to
        ``FALLBACK_MIN_SPEED``: a car heading for a wall at 4 m/s turns tighter at 1 m/s (the deterministic E2E
        policy of the safety sweep crawled off the C-track's tip behind the usual fallback)."""
        steer, speed = copy.copy(self.fallback)(state)
        cap = fallback_speed(state.v_x)
        if cap > FALLBACK_MIN_SPEED:
            try:
                safe = self.clock() < deadline and self.predict(state, (steer, min(speed, cap)), last_command, age, cap,
                                                                heading_limit)[1]
            except PREDICTION_ERRORS:
                safe = False
            if not safe:
                cap = FALLBACK_MIN_SPEED
        return steer, min(speed, cap)

    def _decide(self, proposed: tuple[float, float], applied: tuple[float, float], scale: float | None, timed_out: bool,
                command: tuple[float, float] | None = None, held: bool = False, longest: bool = False) -> Decision:
        d = Decision(scale, applied, applied != proposed, scale is None or longest, timed_out,
                     (abs(applied[0] - proposed[0]), abs(applied[1] - proposed[1])), command, held, longest)
        self.interventions += d.intervened
        self.fallbacks += d.fallback
        self.timeouts += timed_out
        return d


@numba.njit(cache=True)
def _inside(coef, knots, points, spacing, length, left, right, x, y, s_hint):
    """(1 if (x, y) keeps the margin to both boundaries else 0, or -1 if it is not finite; its raceline s)."""
    s, d = project_near(coef, knots, points, spacing, length, x, y, s_hint, WINDOW)
    if not math.isfinite(d):
        return -1, s
    u = s / spacing
    i = min(int(u), left.shape[0] - 2)
    w = u - i
    ok = (1.0 - w) * right[i] + w * right[i + 1] <= d <= (1.0 - w) * left[i] + w * left[i + 1]
    return (1 if ok else 0), s


@numba.njit(cache=True)
def _finite(v):
    for k in range(6):
        if not math.isfinite(v[k]):
            return False
    return True


@numba.njit(cache=True)
def _clip(v, lo, hi):
    return min(max(v, lo), hi)


@numba.njit(cache=True)
def _rollout(x, first, p, l_r, dt, delay, n_ticks, n_step, res_steer, res_speed, residual_mode, backup_steer,
             backup_speed, fallback_cap, has_last, last_steer, last_speed, rl, cp, law, lut, s_ctrl, steer_ctrl,
             coef, knots, points, spacing, length, left, right, heading_limit, cg_ahead, rear):
    """The prediction of ``SafetyFilter.predict`` (its docstring and the module's): ``x`` the model state at the start
    (changed in place), ``first`` the controller's input at the first tick (the estimate: x, y, yaw, v_x, v_y, r), the
    controller (base; E2E: the fallback) as ``PursuitBase.kernel_args`` with its state ``s_ctrl``, ``steer_ctrl``.
    Fills ``rear`` tick by tick; returns (1: all ticks keep the margin (and |heading error| <= ``heading_limit`` at
    the estimate's pose, ``cg_ahead`` behind the model's), 0: the last filled one does not, -1: a non-finite state or
    prediction; ticks filled)."""
    st = first
    s_hint = -1.0
    s_pose = -1.0
    prev_steer, prev_speed = 0.0, 0.0
    for k in range(n_ticks):
        if k < n_step:
            b_steer, b_speed = 0.0, 0.0
            if residual_mode:
                if not _finite(st):
                    return -1, k
                b_steer, b_speed, s_ctrl, steer_ctrl = pursuit_command(rl, cp, law, lut, st[0], st[1], st[2], st[3],
                                                                      s_ctrl, steer_ctrl)
                b_steer, b_speed = _clip(b_steer, -MAX_STEER, MAX_STEER), _clip(b_speed, 0.0, MAX_SPEED)
            steer, speed = b_steer + res_steer, b_speed + res_speed
            if k == 0:  # assumed: the steering and the command acting until the delay has passed are the base's
                if has_last:
                    x[DELTA], prev_steer, prev_speed = last_steer, last_steer, last_speed
                else:
                    x[DELTA] = b_steer
                    prev_steer, prev_speed = (b_steer, b_speed) if residual_mode else (b_steer, max(first[3], 0.0))
        else:
            if not _finite(st):
                return -1, k
            steer, speed, s_ctrl, steer_ctrl = pursuit_command(rl, cp, law, lut, st[0], st[1], st[2], st[3], s_ctrl,
                                                               steer_ctrl)
            steer, speed = _clip(steer, -MAX_STEER, MAX_STEER), _clip(speed, 0.0, MAX_SPEED)
            if residual_mode:
                steer, speed = steer + backup_steer, speed + backup_speed
            else:
                speed = min(speed, fallback_cap)
        steer, speed = _clip(steer, -MAX_STEER, MAX_STEER), _clip(speed, 0.0, MAX_SPEED)
        # one RK4 step per command: within 0.1 mm of the simulator's 5 ms steps over 0.8 s
        if delay > 0.0:
            integrate(x, prev_steer, prev_speed, p, delay, 1)
        integrate(x, steer, speed, p, dt - delay, 1)
        if not _finite(x):
            return -1, k
        prev_steer, prev_speed = steer, speed
        rear[k, 0] = x[X] - l_r * math.cos(x[PSI])
        rear[k, 1] = x[Y] - l_r * math.sin(x[PSI])
        ok, s_hint = _inside(coef, knots, points, spacing, length, left, right, rear[k, 0], rear[k, 1], s_hint)
        if ok <= 0:
            return ok, k + 1
        if heading_limit < math.inf:  # the heading filter's check, at the estimate's pose (cg_ahead behind the model's)
            s_pose, _ = project_near(coef, knots, points, spacing, length, x[X] - cg_ahead * math.cos(x[PSI]),
                                     x[Y] - cg_ahead * math.sin(x[PSI]), s_pose, WINDOW)
            dpsi = (x[PSI] - curve_at(coef, knots, spacing, length, s_pose)[2] + math.pi) % (2.0 * math.pi) - math.pi
            if abs(dpsi) > heading_limit:
                return 0, k + 1
        st = x[:6]
    return 1, n_ticks
