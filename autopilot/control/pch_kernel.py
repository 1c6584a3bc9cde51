"""Compiled step of the fully actuated PCH laws of chapter 4 (``pch``): stage 1 literal (eq 4.44)
or tracking, the stage 2 L2 term (eq 4.69 with the sign of eq 4.15) and the stage 3 adaptive
term (eq 4.73), one call per control tick on float64 arrays.

Written on named floats in the order of the scalar code it replaced (``PCHController.step`` on
its float terms: J1 of eq 2.3, J2 of eq 2.5, d/dt J^-1, M x, C(nu) x of eq 2.11, D(nu) x of
eq 2.32, g of eq 5.5, x^T M x), so the compiled and the interpreted kernel give that code's
values bit for bit (``tests/test_control_speed.py``). On a cold numba cache the interpreted
kernel runs while a child compiles it (``auv/jit.py``).

Constants (``constants``): Q_hat (6), D_a (6), W - B, r_W (3), tracking (1 / 0), L2 (1 / 0),
gamma, l2_sign, adaptive (1 / 0), Phi "corrected" (1 / 0), the estimator gain Q (6), M (36,
row-major), -D derivatives (36).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from auv.jit import BackgroundKernel

from autopilot.kernel_terms import TERMS, J1_rows, damping, matvec, restoring, wrap, xMx

_Q, _DA, _WB, _RW, _TRACK, _L2, _GAMMA, _SIGN, _ADAPT, _CORR, _QA, _M, _ND = (
    0, 6, 12, 13, 16, 17, 18, 19, 20, 21, 22, 28, 64)
N_CONST = 100


def constants(Q_hat, D_a, WB: float, rW, tracking: bool, gamma: float | None, l2_sign: float,
              adaptive_Q, phi_corrected: bool, M, D_derivs) -> np.ndarray:
    c = np.array([*np.ravel(Q_hat), *np.ravel(D_a), WB, *np.ravel(rW), float(tracking),
                  float(gamma is not None), 1.0 if gamma is None else gamma, l2_sign,
                  float(adaptive_Q is not None), float(phi_corrected),
                  *(np.zeros(6) if adaptive_Q is None else np.ravel(adaptive_Q)),
                  *np.ravel(M), *(-np.ravel(np.asarray(D_derivs, dtype=float)))], dtype=float)
    assert c.shape == (N_CONST,)
    return c


@njit(cache=True, error_model="numpy")
def _pch_step(eta, nu, d, v, a, th, dt, c, out):
    """out = [tau (6), H_s] for the state (eta, nu) and the reference (d, v, a) = (eta_d,
    eta_d_dot, eta_d_ddot); th (theta_hat, 6) is moved on in place by stage 3:
        tau = g - J^T Q_hat eta_t - D_a nu_e                                  (eq 4.44)
              [+ M nu_r_dot + C(nu) nu_r + D(nu) nu_r, nu_e = nu - nu_r,      (tracking)
               nu_r = J^-1 eta_d_dot]
              [+ l2_sign 1/2 (nu_e / gamma^2 + h (h . nu_e)), h = Q_hat nu_e] (eq 4.69)
              [- Phi^T theta_hat, theta_hat += dt Q Phi nu_e]                (eq 4.73)
        H_s = 1/2 nu_e^T M nu_e + 1/2 eta_t^T Q_hat eta_t                      (eq 4.41)"""
    x, y, z, phi, theta, psi = eta[0], eta[1], eta[2], eta[3], eta[4], eta[5]
    n3, n4, n5 = nu[3], nu[4], nu[5]
    e0, e1, e2 = x - d[0], y - d[1], z - d[2]                       # eta_t
    e3, e4, e5 = wrap(phi - d[3]), wrap(theta - d[4]), wrap(psi - d[5])
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = J1_rows(cf, sf, ct, st, cp, sp)   # eq 2.3
    q0, q1, q2, q3, q4, q5 = c[_Q], c[_Q + 1], c[_Q + 2], c[_Q + 3], c[_Q + 4], c[_Q + 5]
    w0, w1, w2, w3, w4, w5 = q0 * e0, q1 * e1, q2 * e2, q3 * e3, q4 * e4, q5 * e5
    tt = math.tan(theta)
    g0, g1, g2, g3, g4, g5 = restoring(c[_WB], c[_RW], c[_RW + 1], c[_RW + 2], cf, sf, ct, st)   # eq 5.5
    ctsf, ctcf = ct * sf, ct * cf
    # g - J^T Q_hat eta_t (J1^T on the position rows, J2^T on the angle rows)
    t0 = g0 - (r00 * w0 + r10 * w1 + r20 * w2)
    t1 = g1 - (r01 * w0 + r11 * w1 + r21 * w2)
    t2 = g2 - (r02 * w0 + r12 * w1 + r22 * w2)
    t3 = g3 - w3
    t4 = g4 - (sf * tt * w3 + cf * w4 + sf / ct * w5)
    t5 = g5 - (cf * tt * w3 - sf * w4 + cf / ct * w5)
    ne = np.empty(6)
    if c[_TRACK] == 0.0:
        for i in range(6):
            ne[i] = nu[i]
    else:
        v0, v1, v2, v3, v4, v5 = v[0], v[1], v[2], v[3], v[4], v[5]
        a0, a1, a2, a3, a4, a5 = a[0], a[1], a[2], a[3], a[4], a[5]
        nr = np.empty(6)                                            # nu_r = J^-1 eta_d_dot
        nr[0] = r00 * v0 + r10 * v1 + r20 * v2
        nr[1] = r01 * v0 + r11 * v1 + r21 * v2
        nr[2] = r02 * v0 + r12 * v1 + r22 * v2
        nr[3] = v3 - st * v5
        nr[4] = cf * v4 + ctsf * v5
        nr[5] = -sf * v4 + ctcf * v5
        # d/dt J^-1 (vehicle.kinematics.J_inv_dot): -S(omega) J1^T, and the J2^-1 block
        p_, q_, r_ = n3, n4, n5
        u00, u01, u02 = r_ * r01 - q_ * r02, r_ * r11 - q_ * r12, r_ * r21 - q_ * r22
        u10, u11, u12 = -r_ * r00 + p_ * r02, -r_ * r10 + p_ * r12, -r_ * r20 + p_ * r22
        u20, u21, u22 = q_ * r00 - p_ * r01, q_ * r10 - p_ * r11, q_ * r20 - p_ * r21
        phid = p_ + sf * st / ct * q_ + cf * st / ct * r_
        thd = cf * q_ - sf * r_
        nrd = np.empty(6)                                           # nu_r_dot
        nrd[0] = r00 * a0 + r10 * a1 + r20 * a2 + (u00 * v0 + u01 * v1 + u02 * v2)
        nrd[1] = r01 * a0 + r11 * a1 + r21 * a2 + (u10 * v0 + u11 * v1 + u12 * v2)
        nrd[2] = r02 * a0 + r12 * a1 + r22 * a2 + (u20 * v0 + u21 * v1 + u22 * v2)
        nrd[3] = a3 - st * a5 + -ct * thd * v5
        nrd[4] = cf * a4 + ctsf * a5 + (-sf * phid * v4 + (ct * cf * phid - st * sf * thd) * v5)
        nrd[5] = -sf * a4 + ctcf * a5 + (-cf * phid * v4 + (-ct * sf * phid - st * cf * thd) * v5)
        Mr = np.empty(6)
        matvec(c, _M, nrd, Mr)                                      # M nu_r_dot
        ab = np.empty(6)
        matvec(c, _M, nu, ab)                                       # [a; b] = M nu (eq 2.11)
        b0, b1, b2, b3, b4, b5 = ab[0], ab[1], ab[2], ab[3], ab[4], ab[5]
        x0, x1, x2, x3, x4, x5 = nr[0], nr[1], nr[2], nr[3], nr[4], nr[5]
        C0 = b2 * x4 - b1 * x5                                      # C(nu) nu_r
        C1 = -b2 * x3 + b0 * x5
        C2 = b1 * x3 - b0 * x4
        C3 = b2 * x1 - b1 * x2 + b5 * x4 - b4 * x5
        C4 = -b2 * x0 + b0 * x2 - b5 * x3 + b3 * x5
        C5 = b1 * x0 - b0 * x1 + b4 * x3 - b3 * x4
        Dr = np.empty(6)
        damping(c, _ND, nu, nr, Dr)                                 # D(nu) nu_r
        t0 = t0 + Mr[0] + (C0 + Dr[0])
        t1 = t1 + Mr[1] + (C1 + Dr[1])
        t2 = t2 + Mr[2] + (C2 + Dr[2])
        t3 = t3 + Mr[3] + (C3 + Dr[3])
        t4 = t4 + Mr[4] + (C4 + Dr[4])
        t5 = t5 + Mr[5] + (C5 + Dr[5])
        for i in range(6):
            ne[i] = nu[i] - nr[i]
    u0, u1, u2, u3, u4, u5 = ne[0], ne[1], ne[2], ne[3], ne[4], ne[5]
    tau = np.empty(6)                                               # - D_a nu_e
    tau[0], tau[1], tau[2] = t0 - c[_DA] * u0, t1 - c[_DA + 1] * u1, t2 - c[_DA + 2] * u2
    tau[3], tau[4], tau[5] = t3 - c[_DA + 3] * u3, t4 - c[_DA + 4] * u4, t5 - c[_DA + 5] * u5
    H_s = 0.5 * xMx(c, _M, ne) + 0.5 * ((e0 * q0) * e0 + (e1 * q1) * e1 + (e2 * q2) * e2
                                        + (e3 * q3) * e3 + (e4 * q4) * e4 + (e5 * q5) * e5)
    if c[_L2] != 0.0:                                               # stage 2, eq 4.69
        h0, h1, h2, h3, h4, h5 = q0 * u0, q1 * u1, q2 * u2, q3 * u3, q4 * u4, q5 * u5   # h = nu_e^T Q_hat
        hy = h0 * u0 + h1 * u1 + h2 * u2 + h3 * u3 + h4 * u4 + h5 * u5
        gg, cc = c[_GAMMA] * c[_GAMMA], 0.5 * c[_SIGN]     # gamma^2 as a product (not pow)
        tau[0] = tau[0] + cc * (u0 / gg + h0 * hy)
        tau[1] = tau[1] + cc * (u1 / gg + h1 * hy)
        tau[2] = tau[2] + cc * (u2 / gg + h2 * hy)
        tau[3] = tau[3] + cc * (u3 / gg + h3 * hy)
        tau[4] = tau[4] + cc * (u4 / gg + h4 * hy)
        tau[5] = tau[5] + cc * (u5 / gg + h5 * hy)
    if c[_ADAPT] != 0.0:                                            # stage 3, eq 4.73
        for i in range(6):
            P = -(abs(nu[i]) * nu[i]) if c[_CORR] != 0.0 else -abs(nu[i])   # diagonal of Phi^T
            tau[i] = tau[i] - P * th[i]
            th[i] = th[i] + dt * (P * c[_QA + i] * ne[i])           # Q Phi nu_e
    for i in range(6):
        out[i] = tau[i]
    out[6] = H_s


# called as pch_step(eta, nu, eta_d, eta_d_dot, eta_d_ddot, theta_hat, dt, c, out): compiled,
# or interpreted while a child compiles it on a cold cache (auv/jit.py)
pch_step = BackgroundKernel(_pch_step, __name__, **TERMS)
