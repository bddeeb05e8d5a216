"""Scalar numeric helpers compiled with numba for the 40 Hz hot path (numpy's scalar calls cost µs each)."""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def interp(x: float, xp: np.ndarray, fp: np.ndarray) -> float:
    """np.interp for one scalar on an increasing grid, clamped at both ends."""
    n = xp.shape[0]
    if x <= xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    i = np.searchsorted(xp, x) - 1
    w = (x - xp[i]) / (xp[i + 1] - xp[i])
    return fp[i] + w * (fp[i + 1] - fp[i])


@numba.njit(cache=True)
def interp_periodic(x: float, xp: np.ndarray, fp: np.ndarray, period: float) -> float:
    """Linear interpolation on a closed loop: xp in [0, period), wrapping from the last point to the first."""
    x = x % period
    n = xp.shape[0]
    if x >= xp[n - 1]:
        w = (x - xp[n - 1]) / (period - xp[n - 1] + xp[0])
        return fp[n - 1] + w * (fp[0] - fp[n - 1])
    if x < xp[0]:
        w = (x + period - xp[n - 1]) / (period - xp[n - 1] + xp[0])
        return fp[n - 1] + w * (fp[0] - fp[n - 1])
    i = np.searchsorted(xp, x, side="right") - 1
    w = (x - xp[i]) / (xp[i + 1] - xp[i])
    return fp[i] + w * (fp[i + 1] - fp[i])
