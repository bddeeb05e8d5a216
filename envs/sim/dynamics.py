"""Single-track (bicycle) model with Pacejka lateral tire forces, blended to a kinematic model
at low speed, plus first-order steering servo and a P speed loop; fixed-step RK4 in numba.

State x = [x, y, psi, v_x, v_y, r, delta]: world position, yaw, body-frame velocities,
yaw rate, actual steering angle. Inputs: steering command and speed command.
"""
from __future__ import annotations

import numba
import numpy as np

from envs.sim.vehicle import (
    P_AMAX,
    P_AMIN,
    P_BF,
    P_BR,
    P_CF,
    P_CR,
    P_DF,
    P_DR,
    P_EF,
    P_ER,
    P_H,
    P_IZ,
    P_KP,
    P_LF,
    P_LR,
    P_LT,
    P_M,
    P_MAXSTEER,
    P_MU,
    P_RATE,
    P_TAU,
    P_VDYN,
    P_VKIN,
    P_VMAX,
)

X, Y, PSI, VX, VY, R, DELTA = range(7)
N_STATE = 7
G = 9.81
KIN_RELAX = 0.02  # s: how fast v_y and r settle onto the kinematic constraint at low speed


@numba.njit(cache=True, fastmath=True)
def pacejka(alpha: float, mu_fz: float, B: float, C: float, D: float, E: float) -> float:
    """Lateral force opposing the slip angle alpha."""
    ba = B * alpha
    return -mu_fz * D * np.sin(C * np.arctan(ba - E * (ba - np.arctan(ba))))


@numba.njit(cache=True, fastmath=True)
def blend_weight(vx: float, v_kin: float, v_dyn: float) -> float:
    """0 (kinematic) below v_kin, 1 (dynamic) above v_dyn, smoothstep between."""
    t = (vx - v_kin) / (v_dyn - v_kin)
    if t <= 0.0:
        return 0.0
    if t >= 1.0:
        return 1.0
    return t * t * (3.0 - 2.0 * t)


@numba.njit(cache=True, fastmath=True)
def derivatives(x: np.ndarray, steer_cmd: float, speed_cmd: float, p: np.ndarray, out: np.ndarray) -> None:
    psi, vx, vy, r, delta = x[PSI], x[VX], x[VY], x[R], x[DELTA]
    lf, lr, m = p[P_LF], p[P_LR], p[P_M]
    wb = lf + lr
    # Actuators: servo as first-order lag with a rate limit, speed as a P loop with accel limits.
    d_delta = (steer_cmd - delta) / p[P_TAU]
    d_delta = min(max(d_delta, -p[P_RATE]), p[P_RATE])
    a = p[P_KP] * (speed_cmd - vx)
    a = min(max(a, p[P_AMIN]), p[P_AMAX])

    c, s = np.cos(psi), np.sin(psi)
    out[X] = vx * c - vy * s
    out[Y] = vx * s + vy * c
    out[PSI] = r
    out[DELTA] = d_delta

    w = blend_weight(vx, p[P_VKIN], p[P_VDYN])
    # Kinematic model: v_y and r tied to v_x and delta (no slip).
    tan_d = np.tan(delta)
    dtan = d_delta / (np.cos(delta) ** 2)
    vy_kin = vx * tan_d * lr / wb
    r_kin = vx * tan_d / wb
    k_vx = a
    k_vy = (a * tan_d + vx * dtan) * lr / wb + (vy_kin - vy) / KIN_RELAX
    k_r = (a * tan_d + vx * dtan) / wb + (r_kin - r) / KIN_RELAX
    if w <= 0.0:
        out[VX], out[VY], out[R] = k_vx, k_vy, k_r
        return
    # Dynamic model with Pacejka lateral forces and (optional) longitudinal load transfer.
    transfer = p[P_LT] * m * a * p[P_H] / wb
    fzf = m * G * lr / wb - transfer
    fzr = m * G * lf / wb + transfer
    alpha_f = np.arctan((vy + r * lf) / vx) - delta
    alpha_r = np.arctan((vy - r * lr) / vx)
    fyf = pacejka(alpha_f, p[P_MU] * fzf, p[P_BF], p[P_CF], p[P_DF], p[P_EF])
    fyr = pacejka(alpha_r, p[P_MU] * fzr, p[P_BR], p[P_CR], p[P_DR], p[P_ER])
    cd, sd = np.cos(delta), np.sin(delta)
    d_vx = a - fyf * sd / m + vy * r
    d_vy = (fyr + fyf * cd) / m - vx * r
    d_r = (fyf * lf * cd - fyr * lr) / p[P_IZ]
    out[VX] = w * d_vx + (1.0 - w) * k_vx
    out[VY] = w * d_vy + (1.0 - w) * k_vy
    out[R] = w * d_r + (1.0 - w) * k_r


@numba.njit(cache=True, fastmath=True)
def integrate(x: np.ndarray, steer_cmd: float, speed_cmd: float, p: np.ndarray, dt: float, n_steps: int) -> None:
    """Advance ``x`` in place by ``n_steps`` RK4 steps of ``dt`` with constant commands."""
    steer_cmd = min(max(steer_cmd, -p[P_MAXSTEER]), p[P_MAXSTEER])
    speed_cmd = min(max(speed_cmd, -p[P_VMAX]), p[P_VMAX])
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    k3 = np.empty(N_STATE)
    k4 = np.empty(N_STATE)
    tmp = np.empty(N_STATE)
    for _ in range(n_steps):
        derivatives(x, steer_cmd, speed_cmd, p, k1)
        for i in range(N_STATE):
            tmp[i] = x[i] + 0.5 * dt * k1[i]
        derivatives(tmp, steer_cmd, speed_cmd, p, k2)
        for i in range(N_STATE):
            tmp[i] = x[i] + 0.5 * dt * k2[i]
        derivatives(tmp, steer_cmd, speed_cmd, p, k3)
        for i in range(N_STATE):
            tmp[i] = x[i] + dt * k3[i]
        derivatives(tmp, steer_cmd, speed_cmd, p, k4)
        for i in range(N_STATE):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        x[DELTA] = min(max(x[DELTA], -p[P_MAXSTEER]), p[P_MAXSTEER])


def new_state(x: float = 0.0, y: float = 0.0, psi: float = 0.0, vx: float = 0.0) -> np.ndarray:
    s = np.zeros(N_STATE)
    s[X], s[Y], s[PSI], s[VX] = x, y, psi, vx
    return s
