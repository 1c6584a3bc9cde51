"""A control tick's actuation on thrusters with a lag as one compiled call: the priority
allocation (``autopilot.allocation.PriorityAllocator``), the finiteness check of the command,
the saturation and B_T products the law and the observers are told (``autopilot.core``), and
the thrusters' first-order lag (``ThrusterLag``).

Written operation for operation as the Python float code it replaced: each sum starts at 0.0
and adds the products in column order (what ``B_T @ f`` gives for MARES' B_T, last bits and
signed zeros included), and the comparisons are written as CPython's ``min``/``max`` and numpy's
``minimum``/``maximum`` make them (a NaN stays NaN through the saturation; a NaN candidate never
wins a ``min``). ``tests/test_core_speed.py`` checks it against the vector formulas bit for bit,
compiled and interpreted.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from auv.jit import BackgroundKernel


@njit(cache=True, error_model="numpy")
def _priority_forces(tau, rows_hi, w_hi, n_hi, rows_lo, w_lo, n_lo, f_min, f_max):
    """Thruster forces for ``tau`` with attitude priority (``PriorityAllocator``): per thruster
    k, f_hi = sum of w_hi[k, j] tau[rows_hi[k, j]] over its n_hi[k] attitude terms and f_lo the
    same over its translational terms; f = f_hi + f_lo when every thruster fits in
    [f_min, f_max], else f_hi + s f_lo with the largest s in [0, 1] that fits."""
    n = n_hi.shape[0]
    a = np.empty(n)
    b = np.empty(n)
    f = np.empty(n)
    for k in range(n):
        x = 0.0
        for j in range(n_hi[k]):
            x += w_hi[k, j] * tau[rows_hi[k, j]]
        y = 0.0
        for j in range(n_lo[k]):
            y += w_lo[k, j] * tau[rows_lo[k, j]]
        a[k], b[k] = x, y
        f[k] = x + y
    hi, lo = f[0], f[0]                          # CPython's max(f) and min(f): the first extreme
    for k in range(1, n):
        if f[k] > hi:
            hi = f[k]
        if f[k] < lo:
            lo = f[k]
    if hi <= f_max and lo >= f_min:
        return f
    s = 1.0
    for k in range(n):
        if b[k] > 1e-12:
            c = (f_max - a[k]) / b[k]
            if c < s:                            # min(s, c)
                s = c
        elif b[k] < -1e-12:
            c = (f_min - a[k]) / b[k]
            if c < s:
                s = c
    if not s > 0.0:                              # max(0.0, s)
        s = 0.0
    for k in range(n):
        f[k] = a[k] + s * b[k]
    return f


@njit(cache=True, error_model="numpy")
def _saturated(f, f_min, f_max):
    """f clipped to [f_min, f_max], as ``ThrusterGeometry.saturate`` (np.maximum then
    np.minimum) and ``ThrusterLag`` (min(max(x, lo), hi)) make it: a NaN stays NaN."""
    n = f.shape[0]
    s = np.empty(n)
    for k in range(n):
        x = f[k]
        if x < f_min:
            x = f_min
        if x > f_max:
            x = f_max
        s[k] = x
    return s


@njit(cache=True, error_model="numpy")
def _times(B, f):
    """B_T f (6,): each row a sum from 0.0 in column order."""
    out = np.empty(6)
    for i in range(6):
        acc = 0.0
        for k in range(f.shape[0]):
            acc += B[i, k] * f[k]
        out[i] = acc
    return out


@njit(cache=True, error_model="numpy")
def _actuate(tau, rows_hi, w_hi, n_hi, rows_lo, w_lo, n_lo, f_min, f_max, B, lag_f, a, w):
    """(u, applied, tau_obs, ok) of one tick on thrusters with a lag, ``lag_f`` moved on in place:
    u = the allocated thruster forces (zero when not all finite: ok False); s = sat(u);
    applied = B_T s, the force the law is told; tau_obs = B_T (the lag's mean force over the
    period), what the observers are told: per thruster mean = s + (f_k - s) w,
    f_k <- s + (f_k - s) a (``ThrusterLag``)."""
    u = _priority_forces(tau, rows_hi, w_hi, n_hi, rows_lo, w_lo, n_lo, f_min, f_max)
    n = u.shape[0]
    total = 0.0
    for k in range(n):
        total += u[k]
    ok = math.isfinite(total)                    # math.isfinite(sum(u.tolist()))
    if not ok:
        u = np.zeros(n)
    s = _saturated(u, f_min, f_max)
    applied = _times(B, s) if ok else np.zeros(6)
    mean = np.empty(n)
    for k in range(n):
        fk = lag_f[k]
        mean[k] = s[k] + (fk - s[k]) * w
        lag_f[k] = s[k] + (fk - s[k]) * a
    return u, applied, _times(B, mean), ok


priority_forces = BackgroundKernel(_priority_forces, __name__)
actuate = BackgroundKernel(_actuate, __name__, _priority_forces=_priority_forces,
                           _saturated=_saturated, _times=_times)
