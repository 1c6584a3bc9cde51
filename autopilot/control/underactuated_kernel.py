"""Compiled steps of the underactuated PCH law of chapter 5, one call per control tick on
float64 arrays:
- ``bounded_step``: its bounded form (``underactuated_bounded``): eq 5.15 with the
  bounded-gradient potential, the roll-decoupled map through J at phi = 0, the speed and
  turn-rate governors and H_s;
- ``thesis_step``: eq 5.15 as printed (``underactuated.UnderactuatedPCH``).

Written on named floats in the order of the scalar code they replaced (``UnderactuatedPCH.step``;
``_grad``, ``_potential`` and the speed / turn-rate caps of ``BoundedUnderactuatedPCH``; g and
x^T M x of ``autopilot/kernel_terms.py``), but
for |e_h| = sqrt(e_N^2 + e_E^2), formerly ``math.hypot`` (CPython's own algorithm and numba's
libm differ in the last bit), and squares as products, not ``x ** 2`` (CPython's pow and the
compiled square differ in the last bit for about 1 in 1500 values): the compiled and the
interpreted kernel give the same values bit for bit, and the earlier code's to round-off (<= 1e-12 relative, ``tests/test_control_speed.py``).
Python's ``min(a, b)`` / ``max(a, b)`` are written out as the comparisons they make (the first
argument unless the second is smaller / larger). On a cold numba cache the interpreted kernel
runs while a child compiles it (``auv/jit.py``).

Constants of ``thesis_step`` (``thesis_constants``): q_pos, q_ang, 0 (15), W - B, r_W (3),
D_a (6), the actuated mask (6), M (36, row-major): the layout of the bounded form's, whose
(``constants``) are q_pos, q_ang, k_h, k_z, k_theta, k_psi, d_speed, d_rate, beta,
N_max, m_v - m_u, m_u, Y_vv, u_min, u_max, r_min, r_max, W - B, r_W (3), D_a (6), the actuated
mask (6), M (36, row-major).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from auv.jit import BackgroundKernel

from autopilot.kernel_terms import TERMS, J1_rows, restoring, wrap, xMx

_DA, _MASK, _M = 21, 27, 33
N_CONST = 69
_LOG2 = math.log(2.0)


def constants(q_pos: float, q_ang: float, k_h: float, k_z: float, k_theta: float, k_psi: float,
              d_speed: float, d_rate: float, beta: float, N_max: float, munk: float, m_u: float,
              Y_vv: float, u_min: float, u_max: float, r_min: float, r_max: float, WB: float,
              rW, D_a, mask, M) -> np.ndarray:
    c = np.array([q_pos, q_ang, k_h, k_z, k_theta, k_psi, d_speed, d_rate, beta, N_max, munk, m_u, Y_vv,
                  u_min, u_max, r_min, r_max, WB, *np.ravel(rW), *np.ravel(D_a), *np.ravel(mask),
                  *np.ravel(M)], dtype=float)
    assert c.shape == (N_CONST,)
    return c


@njit(cache=True, error_model="numpy")
def _logcosh(x):
    """log cosh x without overflow."""
    a = abs(x)
    return a + math.log1p(math.exp(-2.0 * a)) - _LOG2


@njit(cache=True, error_model="numpy")
def _bounded_step(eta, nu, d, c, out):
    """out = [tau (6, masked to the actuated axes), H_s, u_ok, r_ok] for the state (eta, nu)
    and the desired pose d:
        tau = g(eta) - D_a nu - J0(eta)^T grad V(eta - d)      (eq 5.15, bounded potential,
                                                                 J0 = J at phi = 0)
              - d_speed (|u| - u_ok)+ sign u e_1 - d_rate (|r| - r_ok)+ sign r e_6,
        H_s = 1/2 nu^T M nu + V(eta - d),  V = sum q k^2 log cosh(e / k) (1/2 q_ang e_phi^2),
    with u_ok = beta N_max / ((m_v - m_u) |v|) in [u_min, u_max] and
    r_ok = (beta N_max / ((m_v - m_u) u))^2 Y_vv / (m_u u) in [r_min, r_max]."""
    q_p, q_a, k_h, k_z, k_t, k_p = c[0], c[1], c[2], c[3], c[4], c[5]
    d_speed, d_rate, beta, N_max, munk, m_u, Y_vv = c[6], c[7], c[8], c[9], c[10], c[11], c[12]
    u_min, u_max, r_min, r_max = c[13], c[14], c[15], c[16]
    WB, xw, yw, zw = c[17], c[18], c[19], c[20]
    x, y, z, phi, theta, psi = eta[0], eta[1], eta[2], eta[3], eta[4], eta[5]
    n0, n1, n2, n3, n4, n5 = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    e0, e1, e2 = x - d[0], y - d[1], z - d[2]
    e3, e4, e5 = wrap(phi - d[3]), wrap(theta - d[4]), wrap(psi - d[5])
    # speed cap (from the sway) and turn-rate cap (from the surge)
    if abs(n1) < 1e-6:
        u_ok = u_max
    else:
        u_ok = beta * N_max / (munk * abs(n1))
        u_ok = u_min if u_min > u_ok else u_ok          # max(., u_min)
        u_ok = u_max if u_max < u_ok else u_ok          # min(., u_max)
    ua = abs(n0)
    if ua < 1e-3:
        r_ok = r_max
    else:
        v_ok = beta * N_max / (munk * ua)
        r_ok = v_ok * v_ok * Y_vv / (m_u * ua)
        r_ok = r_min if r_min > r_ok else r_ok
        r_ok = r_max if r_max < r_ok else r_ok
    # the bounded potential's gradient (the horizontal part bounded radially); |e_h| as a
    # square root: math.hypot differs between CPython (its own algorithm) and numba (libm) in
    # the last bit
    nh = math.sqrt(e0 * e0 + e1 * e1)
    if nh > 1e-9:
        cc = q_p * k_h * math.tanh(nh / k_h)
        w0, w1 = cc * e0 / nh, cc * e1 / nh
    else:
        w0 = w1 = 0.0
    w2 = q_p * k_z * math.tanh(e2 / k_z)
    w3 = q_a * e3                                      # phi_t = 0 (phi_d = phi)
    w4 = q_a * k_t * math.tanh(e4 / k_t)
    w5 = q_a * k_p * math.tanh(e5 / k_p)
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    # roll-decoupled: the errors map through J at phi = 0 (cos 0 = 1, sin 0 = 0), J1 of eq 2.3
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = J1_rows(1.0, 0.0, ct, st, cp, sp)
    tt = math.tan(theta)
    j0 = r00 * w0 + r10 * w1 + r20 * w2
    j1 = r01 * w0 + r11 * w1 + r21 * w2
    j2 = r02 * w0 + r12 * w1 + r22 * w2
    j5 = tt * w3 + 1.0 / ct * w5
    g0, g1, g2, g3, g4, g5 = restoring(WB, xw, yw, zw, cf, sf, ct, st)   # g(eta), eq 5.5
    da = _DA
    t0 = g0 - c[da] * n0 - j0
    t1 = g1 - c[da + 1] * n1 - j1
    t2 = g2 - c[da + 2] * n2 - j2
    t3 = g3 - c[da + 3] * n3 - w3
    t4 = g4 - c[da + 4] * n4 - w4
    t5 = g5 - c[da + 5] * n5 - j5
    over = abs(n0) - u_ok
    if over > 0:                                       # speed governor
        t0 -= d_speed * over * (1.0 if n0 > 0 else -1.0)
    over = abs(n5) - r_ok
    if over > 0:                                       # turn-rate governor
        t5 -= d_rate * over * (1.0 if n5 > 0 else -1.0)
    xMx_ = xMx(c, _M, nu)                             # x^T M x as (x^T M) x
    V = q_p * (k_h * k_h) * _logcosh(nh / k_h) + q_p * (k_z * k_z) * _logcosh(e2 / k_z)
    V += 0.5 * q_a * (e3 * e3)
    V += q_a * (k_t * k_t) * _logcosh(e4 / k_t) + q_a * (k_p * k_p) * _logcosh(e5 / k_p)
    mk = _MASK
    out[0], out[1], out[2] = t0 * c[mk], t1 * c[mk + 1], t2 * c[mk + 2]
    out[3], out[4], out[5] = t3 * c[mk + 3], t4 * c[mk + 4], t5 * c[mk + 5]
    out[6] = 0.5 * xMx_ + V
    out[7], out[8] = u_ok, r_ok


def thesis_constants(q_pos: float, q_ang: float, WB: float, rW, D_a, mask, M) -> np.ndarray:
    c = np.zeros(N_CONST)
    c[0], c[1], c[17] = q_pos, q_ang, WB
    c[18:21], c[_DA:_DA + 6], c[_MASK:_MASK + 6], c[_M:] = np.ravel(rW), np.ravel(D_a), np.ravel(mask), np.ravel(M)
    return c


@njit(cache=True, error_model="numpy")
def _thesis_step(eta, nu, d, c, out):
    """out = [tau (6, masked to the actuated axes), H_s] of eq 5.15 as printed, for the state
    (eta, nu) and the desired pose d (with the LOS attitude):
        tau = g(eta) - D_a nu - J(eta)^T Q_hat eta_t,  Q_hat = diag(q_pos I3, q_ang I3)  (eq 5.15)
        H_s = 1/2 nu^T M nu + 1/2 eta_t^T Q_hat eta_t                               (eq 5.13)"""
    q_p, q_a = c[0], c[1]
    WB, xw, yw, zw = c[17], c[18], c[19], c[20]
    x, y, z, phi, theta, psi = eta[0], eta[1], eta[2], eta[3], eta[4], eta[5]
    e0, e1, e2 = x - d[0], y - d[1], z - d[2]
    e3, e4, e5 = wrap(phi - d[3]), wrap(theta - d[4]), wrap(psi - d[5])
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = J1_rows(cf, sf, ct, st, cp, sp)   # eq 2.3
    w0, w1, w2 = q_p * e0, q_p * e1, q_p * e2                    # Q_hat eta_t
    w3, w4, w5 = q_a * e3, q_a * e4, q_a * e5
    tt = math.tan(theta)
    j0 = r00 * w0 + r10 * w1 + r20 * w2
    j1 = r01 * w0 + r11 * w1 + r21 * w2
    j2 = r02 * w0 + r12 * w1 + r22 * w2
    j4 = sf * tt * w3 + cf * w4 + sf / ct * w5
    j5 = cf * tt * w3 - sf * w4 + cf / ct * w5
    g0, g1, g2, g3, g4, g5 = restoring(WB, xw, yw, zw, cf, sf, ct, st)   # g(eta), eq 5.5
    da, mk = _DA, _MASK                                          # the G1-perp rows are dropped
    out[0] = (g0 - c[da] * nu[0] - j0) * c[mk]
    out[1] = (g1 - c[da + 1] * nu[1] - j1) * c[mk + 1]
    out[2] = (g2 - c[da + 2] * nu[2] - j2) * c[mk + 2]
    out[3] = (g3 - c[da + 3] * nu[3] - w3) * c[mk + 3]
    out[4] = (g4 - c[da + 4] * nu[4] - j4) * c[mk + 4]
    out[5] = (g5 - c[da + 5] * nu[5] - j5) * c[mk + 5]
    V = (e0 * q_p) * e0
    V = V + (e1 * q_p) * e1
    V = V + (e2 * q_p) * e2
    V = V + (e3 * q_a) * e3
    V = V + (e4 * q_a) * e4
    V = V + (e5 * q_a) * e5
    out[6] = 0.5 * xMx(c, _M, nu) + 0.5 * V


# called as bounded_step(eta, nu, d, c, out) / thesis_step(eta, nu, d, c, out): compiled, or interpreted while a child compiles
# it on a cold cache (auv/jit.py)
bounded_step = BackgroundKernel(_bounded_step, __name__, _logcosh=_logcosh, **TERMS)
thesis_step = BackgroundKernel(_thesis_step, __name__, **TERMS)
