"""MPC, the paper's reference controller (appendix "MPC Implementation Details"), in CasADi + IPOPT.

Model: ``controllers/mpc_model.py``, the single-track Pacejka model in curvilinear coordinates
along the raceline with the simulator's vehicle and tire parameters, RK4-discretised.

Optimal control problem over N steps of dt (multiple shooting, built once in the constructor):

    min  sum_{k=1}^{N-1} l(x_k) + 10 l(x_N)                               (terminal weight w_terminal)
         + sum_{k=0}^{N-1} w_da (a_k - a_{k-1})^2 + w_ddelta (delta_k - delta_{k-1})^2
         + sum_{k=1}^{N} w_slack_l1 sigma_k + w_slack_l2 sigma_k^2
    l(x) = w_n n^2 + w_phi phi_ref^2 + w_v (v_x - speed_scale v_race(s))^2
    s.t. x_0 = x_hat,  x_{k+1} = F(x_k, u_k),
         -w_right(s_k) + margin - sigma_k <= n_k <= w_left(s_k) - margin + sigma_k,  sigma_k >= 0,
         a_min <= a_k <= a_max,  |delta_k| <= max_steer,  v_x,k <= v_max.

The paper writes the stage cost with the plain terms w_n n + w_phi phi + w_v (v_x - v_race); here
they are squared (a linear term in a signed error is unbounded below). The track boundaries are
soft: the slack sigma_k (exact L1 penalty plus a small quadratic) keeps the problem feasible when
the car is off the track or the boundary cannot be met, so the controller steers back instead of
failing. (a_{-1}, delta_{-1}) is the previous command, so the rate penalty links the ticks.

Per 40 Hz tick: the estimate is projected into the Frenet frame (``raceline.frenet`` with the
previous s as hint), optionally predicted ``delay_compensation`` seconds ahead with the commands
still in flight, the NLP is solved warm-started from the previous solution shifted by one control
period, and the command is steering = delta_0 and speed = v_x + a_0 * ``speed_lead_time``.
That speed conversion: the car takes a speed command and its motor controller is a P loop,
a = k_p (v_cmd - v_x). With ``speed_lead_time`` = 1 / k_p (the default, 0.1 s for the simulated
car's k_p = 10) the loop produces the planned acceleration a_0 (the command is the speed the plan
reaches 1 / k_p ahead). With ``speed_lead_time`` = the control period (0.025 s) the command is the
planned speed one tick ahead, which the loop chases at only k_p * 0.025 = 1/4 of the planned
acceleration: the car brakes late and runs wide (C-track: 11.28 s with a violation, against
9.88 s clean). The servo lag and the actuation delay are not modelled (``delay_compensation``
can predict over the delay; it did not help in the simulator).

Solver: one IPOPT run per tick, warm-started with the primal and dual solution of the last
converged tick shifted by the time since; if it does not converge (iteration cap, exception), one
cold start from a model roll-out follows (``retry_cold``); if that fails too, the shifted previous
solution gives the command and the tick is counted in ``stats.failures``. Nothing raises inside
the loop. Wall time per solve does not change lap times in the simulator (it waits).

Tuning (``conf/controller/mpc.yaml``, the rules of ``pipeline.tune``: both built-in tracks with
Turbo tires, clean at nominal and at -10 % grip with the nominal model): at speed_scale 1 the MPC
tracks the planned profile almost exactly (9.88 s on the C-track, the plan's 9.88 s), so the lap
time is set by ``speed_scale``. Above 1 the reference asks for more than the plan (planned at 85 %
of the grip limit) and the model's tire limits decide where the car can go faster; a low ``w_v``
(0.3) lets it give up speed rather than the line where it cannot.
"""
from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import casadi as ca
import numpy as np

from controllers.base import Controller
from controllers.mpc_model import (
    DELTA,
    N_U,
    N_X,
    PHI,
    VX,
    A,
    RacelineReference,
    S,
    frenet_dynamics,
    rk4_step,
)
from envs.car import CarState, Scan
from envs.sim.vehicle import TireParams, VehicleParams, load_tires
from envs.tracks.track import Track

ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class MPCParams:
    horizon: int = 20  # N
    dt: float = 0.05  # s per step: N dt = 1 s of look-ahead
    substeps: int = 2  # RK4 steps per MPC step (one step of 0.05 s is unstable on the tire dynamics below ~3 m/s)
    w_n: float = 5.0
    w_phi: float = 1.0
    w_v: float = 0.3
    w_terminal: float = 10.0  # l_f = w_terminal * l
    w_da: float = 0.01
    w_ddelta: float = 5.0
    w_slack_l1: float = 100.0
    w_slack_l2: float = 1000.0
    speed_scale: float = 1.12  # reference speed = speed_scale * planned raceline speed (capped at v_max)
    boundary_margin: float | None = None  # m kept from the boundaries; None: half the car's width
    speed_lead_time: float | None = None  # s: speed command = v_x + a_0 * lead; None: 1 / speed_kp (module doc)
    delay_compensation: float = 0.0  # s: predict the estimate this far ahead before solving
    max_iter: int = 30
    tol: float = 1e-4
    acceptable_tol: float = 1e-2
    warm_start_duals: bool = True
    retry_cold: bool = True  # after a failed warm start, one cold start in the same tick


@dataclass
class SolveStats:
    solves: int = 0
    failures: int = 0  # ticks without a converged solution: the shifted previous solution was used
    cold_starts: int = 0  # IPOPT runs from a model roll-out (first tick, retries after a failed warm start)
    times: list[float] = field(default_factory=list)  # wall seconds per tick (all IPOPT runs of the tick)
    iterations: list[int] = field(default_factory=list)  # per IPOPT run
    converged: list[bool] = field(default_factory=list)  # per tick
    statuses: dict[str, int] = field(default_factory=dict)


class MPCController(Controller):
    """Nonlinear MPC tracking the raceline and its speed profile (see the module docstring)."""

    def __init__(self, track: Track, vehicle: VehicleParams, tires: TireParams, params: MPCParams = MPCParams()):
        if params.horizon < 2 or params.dt <= 0.0 or params.substeps < 1:
            raise ValueError(f"mpc: need horizon >= 2, dt > 0, substeps >= 1 (got {params.horizon}, {params.dt}, {params.substeps})")
        self.track, self.vehicle, self.tires, self.p = track, vehicle, tires, params
        self.ref = RacelineReference(track)
        self.f = frenet_dynamics(vehicle, tires, self.ref.kappa_fn)
        self.F = rk4_step(self.f, params.dt, params.substeps)
        self.margin = vehicle.width / 2.0 if params.boundary_margin is None else params.boundary_margin
        self.speed_lead = 1.0 / vehicle.speed_kp if params.speed_lead_time is None else params.speed_lead_time
        self.stats = SolveStats()
        self._build()
        self.reset()

    # --- NLP ---------------------------------------------------------------------------------
    def _build(self) -> None:
        p, veh, ref = self.p, self.vehicle, self.ref
        Nh = p.horizon
        X = ca.SX.sym("X", N_X, Nh + 1)
        U = ca.SX.sym("U", N_U, Nh)
        Sig = ca.SX.sym("sigma", Nh)
        P = ca.SX.sym("P", N_X + N_U)  # x_hat, previous command (a, delta)
        x_hat, u_prev = P[:N_X], P[N_X:]

        def stage(xk):
            v_ref = ca.fmin(p.speed_scale * ref.v_race_fn(xk[S]), veh.v_max)
            return p.w_n * xk[1] ** 2 + p.w_phi * xk[PHI] ** 2 + p.w_v * (xk[VX] - v_ref) ** 2

        J = 0
        g, lbg, ubg = [X[:, 0] - x_hat], [0.0] * N_X, [0.0] * N_X
        for k in range(Nh):
            g.append(X[:, k + 1] - self.F(X[:, k], U[:, k]))
            lbg += [0.0] * N_X
            ubg += [0.0] * N_X
        for k in range(1, Nh + 1):
            J += (p.w_terminal if k == Nh else 1.0) * stage(X[:, k])
            sk, nk, sig = X[S, k], X[1, k], Sig[k - 1]
            g.append(nk - (ref.w_left_fn(sk) - self.margin) - sig)  # <= 0
            g.append(-nk - (ref.w_right_fn(sk) - self.margin) - sig)  # <= 0
            lbg += [-ca.inf, -ca.inf]
            ubg += [0.0, 0.0]
            J += p.w_slack_l1 * sig + p.w_slack_l2 * sig ** 2
        du = ca.horzcat(U[:, :1] - u_prev, ca.diff(U, 1, 1))
        J += p.w_da * ca.sumsqr(du[A, :]) + p.w_ddelta * ca.sumsqr(du[DELTA, :])

        w = ca.vertcat(ca.vec(X), ca.vec(U), Sig)
        self._nX, self._nU = N_X * (Nh + 1), N_U * Nh
        lbx = np.full(w.shape[0], -np.inf)
        ubx = np.full(w.shape[0], np.inf)
        Xu = ubx[:self._nX].reshape(Nh + 1, N_X)  # a view: vec(X) stacks the columns x_0, x_1, ...
        Xu[1:, VX] = veh.v_max
        Ul, Uu = lbx[self._nX:self._nX + self._nU].reshape(Nh, N_U), ubx[self._nX:self._nX + self._nU].reshape(Nh, N_U)
        Ul[:, A], Uu[:, A] = veh.a_min, veh.a_max
        Ul[:, DELTA], Uu[:, DELTA] = -veh.max_steer, veh.max_steer
        lbx[self._nX + self._nU:] = 0.0
        self._lbx, self._ubx = lbx, ubx
        self._lbg, self._ubg = np.array(lbg), np.array(ubg)
        nlp = {"x": w, "f": J, "g": ca.vertcat(*g), "p": P}
        opts = {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": p.max_iter, "ipopt.tol": p.tol, "ipopt.acceptable_tol": p.acceptable_tol,
            "ipopt.acceptable_iter": 3, "ipopt.mu_strategy": "adaptive", "expand": True,
        }
        # Cold starts (first tick, after a horizon of failures, retries) use IPOPT's own initial point
        # handling; warm starts pass the previous primal and dual solution with minimal bound push.
        self.cold_solver = ca.nlpsol("mpc_cold", "ipopt", nlp, opts)
        self.solver = self.cold_solver
        if p.warm_start_duals:
            opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
                         "ipopt.warm_start_mult_bound_push": 1e-6, "ipopt.warm_start_slack_bound_push": 1e-6})
            self.solver = ca.nlpsol("mpc", "ipopt", nlp, opts)

    def _pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Decision vector of a guess, with the smallest slacks that make its boundary constraints hold."""
        ref, s, n = self.ref, X[S, 1:], X[1, 1:]
        over = np.maximum(n - (np.interp(s, ref.s, ref.w_left) - self.margin),
                          -n - (np.interp(s, ref.s, ref.w_right) - self.margin))
        sig = np.maximum(over, 0.0) + 1e-3
        return np.concatenate([X.T.ravel(), U.T.ravel(), sig])

    def _unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        Nh = self.p.horizon
        X = w[:self._nX].reshape(Nh + 1, N_X).T
        U = w[self._nX:self._nX + self._nU].reshape(Nh, N_U).T
        return X, U, w[self._nX + self._nU:]

    # --- warm start ---------------------------------------------------------------------------
    def _cold_guess(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A roll-out of the model from x0, straight wheels, accelerating towards the reference speed."""
        Nh, p, veh = self.p.horizon, self.p, self.vehicle
        v_ref = min(p.speed_scale * float(np.interp(x0[S], self.ref.s, self.ref.v_race)), veh.v_max)
        U = np.zeros((N_U, Nh))
        U[A] = np.clip(v_ref - x0[VX], veh.a_min, veh.a_max)  # reach the reference in about 1 s
        X = np.empty((N_X, Nh + 1))
        X[:, 0] = x0
        for k in range(Nh):
            X[:, k + 1] = np.array(self.F(X[:, k], U[:, k])).ravel()
        if not np.all(np.isfinite(X)):  # e.g. a state where the Frenet frame is singular
            X = np.repeat(x0[:, None], Nh + 1, axis=1)
            X[S] = x0[S] + max(x0[VX], 1.0) * p.dt * np.arange(Nh + 1)
        return X, U

    def _shifted(self, shift: float) -> tuple[np.ndarray, np.ndarray]:
        """The previous solution advanced by ``shift`` seconds (linear in time, tail extrapolated)."""
        Nh, dt = self.p.horizon, self.p.dt
        X, U = self._X, self._U
        t = np.arange(Nh + 1) * dt + shift
        tk = np.arange(Nh + 1) * dt
        Xs = np.empty_like(X)
        for i in range(N_X):
            Xs[i] = np.interp(t, tk, X[i])
        beyond = t > tk[-1]
        Xs[S, beyond] = X[S, -1] + X[VX, -1] * (t[beyond] - tk[-1])
        idx = np.minimum(((np.arange(Nh) * dt + shift) / dt + 1e-9).astype(int), Nh - 1)
        return Xs, U[:, idx]

    # --- Controller -------------------------------------------------------------------------
    def reset(self) -> None:
        self._s_hint: float | None = None
        self._X: np.ndarray | None = None
        self._U: np.ndarray | None = None
        self._lam_x = self._lam_g = None
        self._u_prev = np.zeros(N_U)  # last command as (a, delta)
        self._age = 0  # control periods since the last converged solution (self._X, self._U)
        self.last_plan: tuple[np.ndarray, np.ndarray] | None = None

    def frenet_state(self, st: CarState) -> np.ndarray:
        s, n, phi = self.track.raceline.frenet(st.x, st.y, st.yaw, self._s_hint)
        self._s_hint = s
        return np.array([s, n, phi, st.v_x, st.v_y, st.yaw_rate])

    def _predict_delay(self, x0: np.ndarray) -> np.ndarray:
        """Advance the estimate over the actuation delay with the last command (RK4, model f)."""
        d = self.p.delay_compensation
        if d <= 0.0:
            return x0
        steps = max(int(math.ceil(d / 0.01)), 1)
        h = d / steps
        x = ca.DM(x0)
        u = ca.DM(self._u_prev)
        for _ in range(steps):
            k1 = self.f(x, u)
            k2 = self.f(x + 0.5 * h * k1, u)
            k3 = self.f(x + 0.5 * h * k2, u)
            k4 = self.f(x + h * k3, u)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out = np.array(x).ravel()
        return out if np.all(np.isfinite(out)) else x0

    def _attempt(self, solver, X: np.ndarray, U: np.ndarray, x0: np.ndarray, duals: bool):
        """One IPOPT run from the guess (X, U); returns the solution vector or None. Never raises."""
        args = dict(x0=self._pack(X, U), p=np.concatenate([x0, self._u_prev]),
                    lbx=self._lbx, ubx=self._ubx, lbg=self._lbg, ubg=self._ubg)
        if duals:
            args.update(lam_x0=self._lam_x, lam_g0=self._lam_g)
        status, w = "exception", None
        try:
            sol = solver(**args)
            stats = solver.stats()
            status = str(stats.get("return_status", "unknown"))
            self.stats.iterations.append(int(stats.get("iter_count", -1)))
            w = np.array(sol["x"]).ravel()
            if status in ACCEPTED and np.all(np.isfinite(w)):
                self._lam_x, self._lam_g = np.array(sol["lam_x"]).ravel(), np.array(sol["lam_g"]).ravel()
            else:
                w = None
        except Exception:  # noqa: BLE001 - the 40 Hz loop must never die in the solver
            w = None
        self.stats.statuses[status] = self.stats.statuses.get(status, 0) + 1
        return w

    def solve(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """Solve from the Frenet state x0 (s in [0, L)); returns (X, U, converged). Never raises.

        Warm start: the last converged solution shifted by the time since it was computed. If that
        fails (and ``retry_cold``), one cold start from a model roll-out follows; if that fails too,
        the shifted solution is returned (and used for the command). After a horizon without a
        converged solution only cold starts are left.
        """
        period = 1.0 / self.rate_hz
        self._age += 1
        t0 = time.perf_counter()
        w = None
        warm = self._X is not None and self._age * period < self.p.horizon * self.p.dt
        if warm:
            Xg, Ug = self._shifted(self._age * period)
            Xg[S] += round((x0[S] - Xg[S, 0]) / self.ref.length) * self.ref.length  # across the seam
            Xg[:, 0] = x0
            w = self._attempt(self.solver, Xg, Ug, x0, self.p.warm_start_duals and self._lam_x is not None)
        if w is None and (not warm or self.p.retry_cold):
            Xc, Uc = self._cold_guess(x0)
            self.stats.cold_starts += 1
            w = self._attempt(self.cold_solver, Xc, Uc, x0, False)
            if not warm:
                Xg, Ug = Xc, Uc
        st = self.stats
        st.times.append(time.perf_counter() - t0)
        st.solves += 1
        st.converged.append(w is not None)
        if w is None:
            st.failures += 1
            return Xg, Ug, False
        X, U, _ = self._unpack(w)
        self._X, self._U, self._age = X, U, 0
        return X, U, True

    def compute(self, state: CarState, scan: Scan | None) -> tuple[float, float]:
        x0 = self._predict_delay(self.frenet_state(state))
        X, U, _ = self.solve(x0)
        a0, d0 = float(U[A, 0]), float(U[DELTA, 0])
        self._u_prev = np.array([a0, d0])
        self.last_plan = (X, U)
        return d0, float(x0[VX]) + a0 * self.speed_lead


def build_mpc(cfg: Mapping[str, Any], track: Track, vehicle: VehicleParams, tires_name: str) -> MPCController:
    """MPC from its config (``conf/controller/mpc.yaml``): MPCParams fields."""
    known = {f.name for f in fields(MPCParams)}
    extra = set(cfg) - known - {"name"}
    if extra:
        raise ValueError(f"unknown parameter(s) for controller 'mpc': {', '.join(sorted(extra))}")
    return MPCController(track, vehicle, load_tires(tires_name), MPCParams(**{k: v for k, v in cfg.items() if k in known}))
