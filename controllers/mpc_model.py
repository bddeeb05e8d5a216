"""The MPC's prediction model (CasADi): the paper's single-track Pacejka model in curvilinear
(Frenet) coordinates along the raceline, RK4-discretised, and the raceline's reference functions.

State x = [s, n, phi_ref, v_x, v_y, r]: progress along the raceline, lateral offset (left > 0),
heading relative to the raceline's tangent, body-frame velocities and yaw rate at the centre of
gravity. Input u = [a, delta]: longitudinal acceleration and steering angle, held over a step.

    ds/dt      = (v_x cos phi - v_y sin phi) / (1 - kappa(s) n)
    dn/dt      =  v_x sin phi + v_y cos phi
    dphi/dt    =  r - kappa(s) ds/dt
    dv_x/dt    =  a + (-F_yf sin delta + m v_y r) / m
    dv_y/dt    =  (F_yr + F_yf cos delta - m v_x r) / m
    dr/dt      =  (F_yf l_f cos delta - F_yr l_r) / I_z

with the simulator's tire model and sign convention (``envs/sim/dynamics.py``):
alpha_f = atan((v_y + r l_f) / v_x) - delta, alpha_r = atan((v_y - r l_r) / v_x),
F_y = -mu F_z D sin(C atan(B alpha - E (B alpha - atan(B alpha)))), F_z from the static axle loads
minus/plus the longitudinal load transfer m a h_cg / L (when ``VehicleParams.load_transfer``).
Beyond the paper's model, and exactly like the simulator, the velocity states are blended to a
kinematic model below ``v_dyn`` (purely kinematic below ``v_kin``): the slip angles are singular
at v_x -> 0 and a standing start must be predictable. The steering is an input held over a step,
so the simulator's steering-rate terms of the kinematic branch vanish.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from envs.sim.dynamics import KIN_RELAX
from envs.sim.vehicle import G, TireParams, VehicleParams
from envs.tracks.track import Track

S, N, PHI, VX, VY, R = range(6)
N_X, N_U = 6, 2
A, DELTA = range(2)


def _pacejka(alpha, mu_fz, B, C, D, E):
    ba = B * alpha
    return -mu_fz * D * ca.sin(C * ca.atan(ba - E * (ba - ca.atan(ba))))


def body_derivatives(vx, vy, r, a, delta, vehicle: VehicleParams, tires: TireParams):
    """(dv_x, dv_y, dr) of the simulator's blended single-track model with the steering held constant."""
    lf, lr, m = vehicle.l_f, vehicle.l_r, vehicle.m
    wb = lf + lr
    t = ca.fmin(ca.fmax((vx - vehicle.v_kin) / (vehicle.v_dyn - vehicle.v_kin), 0.0), 1.0)
    w = t * t * (3.0 - 2.0 * t)
    # kinematic branch (no slip), v_y and r relaxed onto the constraint as in the simulator
    tan_d = ca.tan(delta)
    k_vy = a * tan_d * lr / wb + (vx * tan_d * lr / wb - vy) / KIN_RELAX
    k_r = a * tan_d / wb + (vx * tan_d / wb - r) / KIN_RELAX
    # dynamic branch; the slip angles only matter where w > 0, i.e. v_x > v_kin (guard the division)
    transfer = (m * a * vehicle.h_cg / wb) if vehicle.load_transfer else 0.0
    fzf = m * G * lr / wb - transfer
    fzr = m * G * lf / wb + transfer
    vx_safe = ca.fmax(vx, vehicle.v_kin)
    alpha_f = ca.atan((vy + r * lf) / vx_safe) - delta
    alpha_r = ca.atan((vy - r * lr) / vx_safe)
    f, rr = tires.front, tires.rear
    fyf = _pacejka(alpha_f, tires.mu * fzf, f.B, f.C, f.D, f.E)
    fyr = _pacejka(alpha_r, tires.mu * fzr, rr.B, rr.C, rr.D, rr.E)
    cd, sd = ca.cos(delta), ca.sin(delta)
    d_vx = a - fyf * sd / m + vy * r
    d_vy = (fyr + fyf * cd) / m - vx * r
    d_r = (fyf * lf * cd - fyr * lr) / vehicle.I_z
    return w * d_vx + (1.0 - w) * a, w * d_vy + (1.0 - w) * k_vy, w * d_r + (1.0 - w) * k_r


def frenet_dynamics(vehicle: VehicleParams, tires: TireParams, kappa: ca.Function) -> ca.Function:
    """Continuous-time f(x, u) -> dx/dt with the raceline curvature ``kappa(s)``."""
    x = ca.SX.sym("x", N_X)
    u = ca.SX.sym("u", N_U)
    s, n, phi, vx, vy, r = (x[i] for i in range(N_X))
    k = kappa(s)
    ds = (vx * ca.cos(phi) - vy * ca.sin(phi)) / (1.0 - k * n)
    dn = vx * ca.sin(phi) + vy * ca.cos(phi)
    dphi = r - k * ds
    dvx, dvy, dr = body_derivatives(vx, vy, r, u[A], u[DELTA], vehicle, tires)
    return ca.Function("f", [x, u], [ca.vertcat(ds, dn, dphi, dvx, dvy, dr)], ["x", "u"], ["xdot"])


def rk4_step(f: ca.Function, dt: float, substeps: int = 1) -> ca.Function:
    """x_{k+1} = F(x_k, u_k): ``substeps`` classical RK4 steps of dt / substeps with u held."""
    x = ca.SX.sym("x", N_X)
    u = ca.SX.sym("u", N_U)
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        k1 = f(xk, u)
        k2 = f(xk + 0.5 * h * k1, u)
        k3 = f(xk + 0.5 * h * k2, u)
        k4 = f(xk + h * k3, u)
        xk = xk + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return ca.Function("F", [x, u], [xk], ["x", "u"], ["x_next"])


class RacelineReference:
    """The raceline's curvature, planned speed and track half-widths as smooth functions of s.

    Tabulated every ``spacing`` metres and fitted with CasADi B-splines over an unwrapped s range of
    [-``before``, 2 L + ``after``]: a horizon that starts anywhere in [0, L) stays inside it. The
    half-widths are the distances from the raceline to the left and right boundaries along the
    raceline's normal (from ``Track.boundaries_at``).
    """

    def __init__(self, track: Track, spacing: float = 0.05, before: float = 5.0, after: float = 20.0):
        rl = track.raceline
        self.length = L = rl.length
        s = np.arange(-before, 2.0 * L + after, spacing)
        sm = np.mod(s, L)
        curve = rl.curve
        self.s = s
        self.kappa = np.asarray(curve.curvature(sm), dtype=float)
        self.v_race = np.interp(sm, np.append(rl.s, L), np.append(rl.vx, rl.vx[0]))
        left, right = track.boundaries_at(sm)
        pos, nrm = curve.position(sm), curve.normal(sm)
        self.w_left = np.einsum("ij,ij->i", left - pos, nrm)
        self.w_right = np.einsum("ij,ij->i", pos - right, nrm)
        if np.any(self.w_left <= 0.0) or np.any(self.w_right <= 0.0):
            raise ValueError(f"track {track.name!r}: the raceline leaves the track (non-positive half-width)")
        grid = [s]
        self.kappa_fn = ca.interpolant("kappa", "bspline", grid, self.kappa)
        self.v_race_fn = ca.interpolant("v_race", "bspline", grid, self.v_race)
        self.w_left_fn = ca.interpolant("w_left", "bspline", grid, self.w_left)
        self.w_right_fn = ca.interpolant("w_right", "bspline", grid, self.w_right)
