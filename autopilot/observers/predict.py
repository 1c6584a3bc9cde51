"""Compiled per-tick numerics of the observers: their forward-Euler predictions from t to t_end
and the fused observer's dead reckoning, one call per control tick, on float64 arrays (no I/O,
no allocation).

- ``pch_advance``: the PCH observer (``pch``): eqs 2.14-2.15 plus the injection of eq 6.27
  with the erratum sign (times ``injection_sign``), each innovation used while its sample is
  at most max_age old;
- ``lyapunov_advance``: the Lyapunov observer's prediction (``lyapunov``): eq 2.15 with the
  bias force J^T b, b' = -b / T, plus its attitude and rate injections at the INS rate;
- ``fused_tick``: the fused observer's tick (``fused``): the PCH prediction, the dead-reckoned
  position p_dr and the drift integral Gamma, the correction dp + G d predicted to now and the
  blend of a fix's step; the Kalman filter at the fixes stays in numpy.

Written on named floats in the order of the scalar code they replace (J1 of eq 2.3, J2 of
eq 2.5 corrected, C(nu) y = [y2 x a; y1 x a + y2 x b] with [a; b] = M nu (eq 2.11), D(nu) y =
-sum_j D_ij |nu_j| y_j (eq 2.32), g of eq 5.5), so the compiled and the interpreted kernel give
the same values bit for bit (``tests/test_observer_speed.py``). Compiled on first use (with
``error_model="numpy"``: a division by zero gives inf / NaN, as the interpreted kernel's
numpy floats do, never an exception inside a tick); on a cold numba cache the interpreted
kernel runs while a child compiles it (``auv/jit.py``).

A sample "not held" is passed with t_meas = -inf (t - t_meas <= max_age is then false).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from auv.jit import BackgroundKernel
from auv.vehicle.model import VehicleModel

NO_SAMPLE = -math.inf

# constants of pch_advance: lambda_z, D_o1 lambda_z, max_age, injection_sign, h_max, W - B,
# r_W (3), M (36, row-major), M^-1 (36), D derivatives (36), Lambda2 (3), D_o2 Lambda2 (3),
# diag D_o3 (6)
_P_M, _P_N, _P_D, _P_L, _P_K, _P_O = 9, 45, 81, 117, 120, 123
N_PCH = 129

# constants of lyapunov_advance: att_rate, rate_rate, use_gyro (1 / 0), bias_T, h_max, W - B,
# r_W (3), M (36), M^-1 (36), D derivatives (36)
_L_M, _L_N, _L_D = 9, 45, 81
N_LYAPUNOV = 117


def _model_rows(model: VehicleModel) -> list[float]:
    return [*np.ravel(model.M).tolist(), *np.ravel(model.M_inv).tolist(),
            *np.ravel(model.params.D_derivs).tolist()]


def pch_constants(model: VehicleModel, lambda_z: float, D_o1: float, max_age: float,
                  injection_sign: float, h_max: float, Lambda2, D_o2, D_o3) -> np.ndarray:
    """The constants array of ``pch_advance`` (gains as in ``pch.PCHObserverGains``)."""
    c = np.array([float(lambda_z), float(D_o1 * lambda_z), float(max_age), float(injection_sign),
                  float(h_max), float(model.WB), *map(float, model.rW), *_model_rows(model),
                  *map(float, Lambda2), *(np.asarray(D_o2, dtype=float) * np.asarray(Lambda2, dtype=float)).tolist(),
                  *map(float, D_o3)])
    assert c.shape == (N_PCH,)
    return c


def lyapunov_constants(model: VehicleModel, att_rate: float, rate_rate: float, use_gyro: bool,
                       bias_T: float, h_max: float) -> np.ndarray:
    """The constants array of ``lyapunov_advance``."""
    c = np.array([float(att_rate), float(rate_rate), 1.0 if use_gyro else 0.0, float(bias_T), float(h_max),
                  float(model.WB), *map(float, model.rW), *_model_rows(model)])
    assert c.shape == (N_LYAPUNOV,)
    return c


@njit(cache=True, error_model="numpy")
def _rows(c, o, x0, x1, x2, x3, x4, x5):
    """A x for the 6 x 6 A = c[o:o+36] (row-major), each row's six products summed left to
    right (zeros included, as the scalar code did)."""
    return (c[o] * x0 + c[o + 1] * x1 + c[o + 2] * x2 + c[o + 3] * x3 + c[o + 4] * x4 + c[o + 5] * x5,
            c[o + 6] * x0 + c[o + 7] * x1 + c[o + 8] * x2 + c[o + 9] * x3 + c[o + 10] * x4 + c[o + 11] * x5,
            c[o + 12] * x0 + c[o + 13] * x1 + c[o + 14] * x2 + c[o + 15] * x3 + c[o + 16] * x4 + c[o + 17] * x5,
            c[o + 18] * x0 + c[o + 19] * x1 + c[o + 20] * x2 + c[o + 21] * x3 + c[o + 22] * x4 + c[o + 23] * x5,
            c[o + 24] * x0 + c[o + 25] * x1 + c[o + 26] * x2 + c[o + 27] * x3 + c[o + 28] * x4 + c[o + 29] * x5,
            c[o + 30] * x0 + c[o + 31] * x1 + c[o + 32] * x2 + c[o + 33] * x3 + c[o + 34] * x4 + c[o + 35] * x5)


@njit(cache=True, error_model="numpy")
def _pch_advance(x, t, t_end, tau, c, dep, ins):
    """Move x = [eta_hat, nu_hat] (12, in place) from t to t_end in forward-Euler sub-steps of
    at most h_max and return the time reached:
        eta_hat' = J(eta_hat) nu_hat + D_o Lambda e_eta                       (eq 2.14 + 6.27)
        M nu_hat' = tau - C nu_hat - D nu_hat - g + J1^T Lambda1 e_eta1 + J2^T Lambda2 e_eta2
                    + (D_o3 - C - D) e_nu                                       (eq 2.15 + 6.27)
    (the injection times injection_sign; erratum: with e = x - x_hat its sign is the negative
    of eq 6.27 as printed). dep = [t_meas, depth], ins = [t_meas, euler (3), velocity (3),
    omega (3)]: the held samples; c: ``pch_constants``."""
    lz, do1lz, max_age, sgn, h_max = c[0], c[1], c[2], c[3], c[4]
    WB, xw, yw, zw = c[5], c[6], c[7], c[8]
    M, N, D, L, K, O = _P_M, _P_N, _P_D, _P_L, _P_K, _P_O
    T0, T1, T2, T3, T4, T5 = tau[0], tau[1], tau[2], tau[3], tau[4], tau[5]
    x0, x1, x2, x3, x4, x5 = x[0], x[1], x[2], x[3], x[4], x[5]
    u, v, w, p, q, r = x[6], x[7], x[8], x[9], x[10], x[11]
    cos, sin, tan, atan2 = math.cos, math.sin, math.tan, math.atan2
    while t < t_end - 1e-12:
        h = min(h_max, t_end - t)
        cf, sf, ct, st, cp, sp, tt = cos(x3), sin(x3), cos(x4), sin(x4), cos(x5), sin(x5), tan(x4)
        # J1 (eq 2.3), J2 (eq 2.5, corrected last row)
        r00, r01, r02 = cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st
        r10, r11, r12 = sp * ct, cp * cf + sf * st * sp, -cp * sf + sp * cf * st
        r20, r21, r22 = -st, ct * sf, cf * ct
        j01, j02, j21, j22 = sf * tt, cf * tt, sf / ct, cf / ct
        ed0 = r00 * u + r01 * v + r02 * w
        ed1 = r10 * u + r11 * v + r12 * w
        ed2 = r20 * u + r21 * v + r22 * w
        ed3 = p + j01 * q + j02 * r
        ed4 = cf * q - sf * r
        ed5 = j21 * q + j22 * r
        # [a; b] = M nu (eq 2.11)
        a0, a1, a2, b0, b1, b2 = _rows(c, M, u, v, w, p, q, r)
        # the velocity injection (D_o3 - C - D) e_nu joins the model's -C nu - D nu: with
        # y = nu + s e_nu (C(nu) y and D(nu) y are linear in y) the force is
        #     tau - C(nu) y - D(nu) y - g + s [D_o3 e_nu + J1^T Lambda1 e_eta1 + J2^T Lambda2 e_eta2]
        y0, y1, y2, y3, y4, y5 = u, v, w, p, q, r
        ie2 = ie3 = ie4 = ie5 = 0.0
        i0 = i1 = i2 = i3 = i4 = i5 = 0.0
        if t - dep[0] <= max_age:
            e_z = dep[1] - x2
            ie2 = do1lz * e_z
            fz = lz * e_z                                       # J1^T [0, 0, lambda_z e_z]
            i0, i1, i2 = r20 * fz, r21 * fz, r22 * fz
        if t - ins[0] <= max_age:
            d = ins[1] - x3
            ea0 = atan2(sin(d), cos(d))
            d = ins[2] - x4
            ea1 = atan2(sin(d), cos(d))
            d = ins[3] - x5
            ea2 = atan2(sin(d), cos(d))
            ie3, ie4, ie5 = c[K] * ea0, c[K + 1] * ea1, c[K + 2] * ea2      # D_o2 Lambda2 e_a
            l0, l1, l2 = c[L] * ea0, c[L + 1] * ea1, c[L + 2] * ea2          # J2^T Lambda2 e_a
            i3 = l0
            i4 = j01 * l0 + cf * l1 + j21 * l2
            i5 = j02 * l0 - sf * l1 + j22 * l2
            e0, e1, e2 = ins[4] - u, ins[5] - v, ins[6] - w                # e_nu
            e3, e4, e5 = ins[7] - p, ins[8] - q, ins[9] - r
            i0 += c[O] * e0
            i1 += c[O + 1] * e1
            i2 += c[O + 2] * e2
            i3 += c[O + 3] * e3
            i4 += c[O + 4] * e4
            i5 += c[O + 5] * e5
            if sgn == 1.0:
                y0, y1, y2, y3, y4, y5 = u + e0, v + e1, w + e2, p + e3, q + e4, r + e5
            else:
                y0, y1, y2 = u + sgn * e0, v + sgn * e1, w + sgn * e2
                y3, y4, y5 = p + sgn * e3, q + sgn * e4, r + sgn * e5
        if sgn != 1.0:                                          # 1.0 * x == x: skip the products
            ie2, ie3, ie4, ie5 = sgn * ie2, sgn * ie3, sgn * ie4, sgn * ie5
            i0, i1, i2, i3, i4, i5 = sgn * i0, sgn * i1, sgn * i2, sgn * i3, sgn * i4, sgn * i5
        # |nu_j| y_j: -D(nu) y = sum_j D_ij |nu_j| y_j (eq 2.32)
        w0, w1, w2, w3, w4, w5 = abs(u) * y0, abs(v) * y1, abs(w) * y2, abs(p) * y3, abs(q) * y4, abs(r) * y5
        d0, d1, d2, d3, d4, d5 = _rows(c, D, w0, w1, w2, w3, w4, w5)   # -D(nu) y, row by row
        ctsf, ctcf = ct * sf, ct * cf                           # g(eta), eq 5.5
        # force: tau - C(nu) y - D(nu) y - g + injection
        f0 = (T0 - (y4 * a2 - y5 * a1) + d0 - WB * st + i0)
        f1 = (T1 - (y5 * a0 - y3 * a2) + d1 + WB * ctsf + i1)
        f2 = (T2 - (y3 * a1 - y4 * a0) + d2 + WB * ctcf + i2)
        f3 = (T3 - (y1 * a2 - y2 * a1 + y4 * b2 - y5 * b1) + d3 - (-yw * ctcf + zw * ctsf) + i3)
        f4 = (T4 - (y2 * a0 - y0 * a2 + y5 * b0 - y3 * b2) + d4 - (zw * st + xw * ctcf) + i4)
        f5 = (T5 - (y0 * a1 - y1 * a0 + y3 * b1 - y4 * b0) + d5 - (-xw * ctsf - yw * st) + i5)
        x0 += h * ed0
        x1 += h * ed1
        x2 += h * (ed2 + ie2)
        d = x3 + h * (ed3 + ie3)
        x3 = atan2(sin(d), cos(d))
        d = x4 + h * (ed4 + ie4)
        x4 = atan2(sin(d), cos(d))
        d = x5 + h * (ed5 + ie5)
        x5 = atan2(sin(d), cos(d))
        n0, n1, n2, n3, n4, n5 = _rows(c, N, f0, f1, f2, f3, f4, f5)     # M^-1 force
        u += h * n0
        v += h * n1
        w += h * n2
        p += h * n3
        q += h * n4
        r += h * n5
        t += h
    x[0], x[1], x[2], x[3], x[4], x[5] = x0, x1, x2, x3, x4, x5
    x[6], x[7], x[8], x[9], x[10], x[11] = u, v, w, p, q, r
    return t


@njit(cache=True, error_model="numpy")
def _lyapunov_advance(x, t, t_end, tau, c, ins):
    """Move x = [eta_hat, nu_hat, b_hat] (18, in place) from t to t_end in forward-Euler
    sub-steps of at most h_max and return the time reached: eta' = J(eta) nu (eqs 2.3, 2.5)
    plus att_rate x the wrapped attitude error, nu' of eq 2.15 with the bias force J^T b
    (plus rate_rate x the body-rate error when use_gyro), b' = -b / T; the injections while
    the INS sample ins = [t_meas, euler (3), omega (3)] is under 0.5 s old. c:
    ``lyapunov_constants``."""
    ar, rr, gyro, bT, h_max = c[0], c[1], c[2], c[3], c[4]
    WB, xw, yw, zw = c[5], c[6], c[7], c[8]
    M, N, D = _L_M, _L_N, _L_D
    x0, x1, x2, x3, x4, x5 = x[0], x[1], x[2], x[3], x[4], x[5]
    u, v, w, p, q, r = x[6], x[7], x[8], x[9], x[10], x[11]
    c0, c1, c2, c3, c4, c5 = x[12], x[13], x[14], x[15], x[16], x[17]
    T0, T1, T2, T3, T4, T5 = tau[0], tau[1], tau[2], tau[3], tau[4], tau[5]
    t_ins, em0, em1, em2, wm0, wm1, wm2 = ins[0], ins[1], ins[2], ins[3], ins[4], ins[5], ins[6]
    cos, sin, tan, atan2 = math.cos, math.sin, math.tan, math.atan2
    while t < t_end - 1e-12:
        h = min(h_max, t_end - t)
        # J1 (eq 2.3) and J2 (eq 2.5, corrected)
        cf, sf = cos(x3), sin(x3)
        ct, st = cos(x4), sin(x4)
        cp, sp = cos(x5), sin(x5)
        tt4 = tan(x4)
        R0, R1, R2 = cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st
        R3, R4, R5 = sp * ct, cp * cf + sf * st * sp, -cp * sf + sp * cf * st
        R6, R7, R8 = -st, ct * sf, cf * ct
        J1_, J2_, J4, J5, J7, J8 = sf * tt4, cf * tt4, cf, -sf, sf / ct, cf / ct
        ed0 = R0 * u + R1 * v + R2 * w
        ed1 = R3 * u + R4 * v + R5 * w
        ed2 = R6 * u + R7 * v + R8 * w
        ed3 = p + J1_ * q + J2_ * r
        ed4 = J4 * q + J5 * r
        ed5 = J7 * q + J8 * r
        # tau + J^T b (the moment part only when b2 != 0, as VehicleModel.bias_force)
        t0 = T0 + (R0 * c0 + R3 * c1 + R6 * c2)
        t1 = T1 + (R1 * c0 + R4 * c1 + R7 * c2)
        t2 = T2 + (R2 * c0 + R5 * c1 + R8 * c2)
        t3, t4, t5 = T3, T4, T5
        if c3 != 0.0 or c4 != 0.0 or c5 != 0.0:
            t3 += c3
            t4 += J1_ * c3 + J4 * c4 + J7 * c5
            t5 += J2_ * c3 + J5 * c4 + J8 * c5
        # M nu_dot = tau + J^T b - C(nu) nu - D(nu) nu - g(eta) (eq 2.15; C of eq 2.11 in its
        # Kirchhoff form with [a; b] = M nu, D of eq 2.32, g of eq 5.5 with r3 = J1's last row)
        a0, a1, a2, b0, b1, b2 = _rows(c, M, u, v, w, p, q, r)
        w0, w1, w2, w3, w4, w5 = abs(u) * u, abs(v) * v, abs(w) * w, abs(p) * p, abs(q) * q, abs(r) * r
        d0, d1, d2, d3, d4, d5 = _rows(c, D, w0, w1, w2, w3, w4, w5)   # -D(nu) y, row by row
        ctsf, ctcf = R7, R8                               # g(eta), eq 5.5: r3 = J1's last row
        f0 = (t0 - (q * a2 - r * a1) + d0 - WB * st)
        f1 = (t1 - (r * a0 - p * a2) + d1 + WB * ctsf)
        f2 = (t2 - (p * a1 - q * a0) + d2 + WB * ctcf)
        f3 = (t3 - (v * a2 - w * a1 + q * b2 - r * b1) + d3 - (-yw * ctcf + zw * ctsf))
        f4 = (t4 - (w * a0 - u * a2 + r * b0 - p * b2) + d4 - (zw * st + xw * ctcf))
        f5 = (t5 - (u * a1 - v * a0 + p * b1 - q * b0) + d5 - (-xw * ctsf - yw * st))
        nd0, nd1, nd2, nd3, nd4, nd5 = _rows(c, N, f0, f1, f2, f3, f4, f5)   # M^-1 force
        if t - t_ins < 0.5:                               # attitude (and rate) injection
            d = em0 - x3
            ed3 += ar * atan2(sin(d), cos(d))
            d = em1 - x4
            ed4 += ar * atan2(sin(d), cos(d))
            d = em2 - x5
            ed5 += ar * atan2(sin(d), cos(d))
            if gyro != 0.0:
                nd3 += rr * (wm0 - p)
                nd4 += rr * (wm1 - q)
                nd5 += rr * (wm2 - r)
        x0, x1, x2 = x0 + h * ed0, x1 + h * ed1, x2 + h * ed2
        d = x3 + h * ed3
        x3 = atan2(sin(d), cos(d))
        d = x4 + h * ed4
        x4 = atan2(sin(d), cos(d))
        d = x5 + h * ed5
        x5 = atan2(sin(d), cos(d))
        u, v, w = u + h * nd0, v + h * nd1, w + h * nd2
        p, q, r = p + h * nd3, q + h * nd4, r + h * nd5
        c0, c1, c2 = c0 - h * c0 / bT, c1 - h * c1 / bT, c2 - h * c2 / bT
        c3, c4, c5 = c3 - h * c3 / bT, c4 - h * c4 / bT, c5 - h * c5 / bT
        t += h
    x[0], x[1], x[2], x[3], x[4], x[5] = x0, x1, x2, x3, x4, x5
    x[6], x[7], x[8], x[9], x[10], x[11] = u, v, w, p, q, r
    x[12], x[13], x[14], x[15], x[16], x[17] = c0, c1, c2, c3, c4, c5
    return t


# the fused observer's state (``fused_tick``): self.t (the last output), p_dr (2), Gamma (4, the
# integral of G dt, row-major), Gamma at t_fix (4), the filter's x = [dp (2), d (2)], the
# correction shown (2), the part of the fix steps not yet shown (2), the INS origin (its
# position_dr (2) and p_dr (2) at the first INS used), 1.0 once the origin is set, the
# correction predicted to now before this tick's fixes (2), the INS sample dead reckoning
# uses: [t_meas (-inf: none), position_dr (2)]
F_T, F_PDR, F_GAMMA, F_GAMMA_FIX, F_X, F_SHOWN, F_JUMP, F_ORIGIN, F_HAS_ORIGIN, F_BEFORE, F_DR = (
    0, 1, 3, 7, 11, 15, 17, 19, 23, 24, 26)
N_FUSED = 29
ADVANCE, BLEND = 1, 2          # the phases of fused_tick


@njit(cache=True, error_model="numpy")
def _fused_tick(xp, t_pch, t_end, tau, cp, dep, ins, t, f, cf, phases, out):
    """One tick of the fused observer at time t (``fused``): with ``phases`` & ADVANCE, the PCH
    observer's prediction of x_hat = xp from t_pch to t (``_pch_advance``; cp, dep, ins as
    there), then the dead reckoning from f's time to t,
        Gamma += G dt, G = R(psi_hat) (cf[0] = 1: body-frame drift) or I,
        p_dr = the INS position_dr increments from its origin + the PCH velocity x the sample's
               age (the newest INS sample the PCH observer holds with a finite position_dr:
               ins[10:12], ins[12] = 1), or p_dr + the PCH position's move (cf[1] = 1: model
               dead reckoning, or no such INS sample yet),
    and the correction predicted to now, dp + (Gamma - Gamma_fix) d (into f's "before"); with
    ``phases`` & BLEND, the blend of the step the fixes of this tick made (a = (t - t_out) /
    blend_s, cf[2] = blend_s), the output x_hat (into ``out``: xp with p_dr + the correction
    shown as its position) and f's time moved to t. Returns the PCH observer's time."""
    if phases & ADVANCE:
        p0, p1 = xp[0], xp[1]
        t_pch = _pch_advance(xp, t_pch, t_end, tau, cp, dep, ins)
        step0, step1 = xp[0] - p0, xp[1] - p1
        d = t - f[F_T]
        dt = 0.0 if 0.0 > d else d                        # max(t - self.t, 0.0)
        c, s = math.cos(xp[5]), math.sin(xp[5])           # R(psi_hat), once per tick
        g = F_GAMMA
        if cf[0] != 0.0:                                  # G = R(psi_hat)
            f[g], f[g + 1], f[g + 2], f[g + 3] = f[g] + c * dt, f[g + 1] + -s * dt, f[g + 2] + s * dt, f[g + 3] + c * dt
        else:                                             # G = I
            f[g], f[g + 1], f[g + 2], f[g + 3] = f[g] + dt, f[g + 1] + 0.0 * dt, f[g + 2] + 0.0 * dt, f[g + 3] + dt
        if ins[12] != 0.0 and ins[0] > f[F_DR]:          # a newer INS sample with a finite position_dr
            f[F_DR], f[F_DR + 1], f[F_DR + 2] = ins[0], ins[10], ins[11]
        dr = f[F_DR:F_DR + 3]
        pd0, pd1 = f[F_PDR], f[F_PDR + 1]
        if cf[1] != 0.0 or dr[0] == -math.inf:
            f[F_PDR], f[F_PDR + 1] = pd0 + step0, pd1 + step1
        else:
            u, v = xp[6], xp[7]
            vn, ve = c * u - s * v, s * u + c * v         # the PCH velocity (between INS samples)
            d = t - dr[0]
            age = 0.0 if 0.0 > d else d
            o = F_ORIGIN
            if f[F_HAS_ORIGIN] == 0.0:                    # p_dr moved on to t first
                f[o], f[o + 1] = dr[1], dr[2]
                f[o + 2], f[o + 3] = (pd0 + step0) - vn * age, (pd1 + step1) - ve * age
                f[F_HAS_ORIGIN] = 1.0
            f[F_PDR] = f[o + 2] + (dr[1] - f[o]) + vn * age
            f[F_PDR + 1] = f[o + 3] + (dr[2] - f[o + 1]) + ve * age
        g, gf, x = F_GAMMA, F_GAMMA_FIX, F_X               # dp + G d, G = Gamma - Gamma_fix
        f[F_BEFORE] = f[x] + ((f[g] - f[gf]) * f[x + 2] + (f[g + 1] - f[gf + 1]) * f[x + 3])
        f[F_BEFORE + 1] = f[x + 1] + ((f[g + 2] - f[gf + 2]) * f[x + 2] + (f[g + 3] - f[gf + 3]) * f[x + 3])
    if phases & BLEND:
        g, gf, x = F_GAMMA, F_GAMMA_FIX, F_X               # the correction predicted to now
        tg0 = f[x] + ((f[g] - f[gf]) * f[x + 2] + (f[g + 1] - f[gf + 1]) * f[x + 3])
        tg1 = f[x + 1] + ((f[g + 2] - f[gf + 2]) * f[x + 2] + (f[g + 3] - f[gf + 3]) * f[x + 3])
        blend_s = cf[2]
        if blend_s <= 0:
            a = 1.0
        else:
            d = t - f[F_T]
            a = (d if d > 0.0 else 0.0) / blend_s         # min(1.0, max(0.0, t - self.t) / blend_s)
            a = a if a < 1.0 else 1.0
        j0 = (1.0 - a) * (f[F_JUMP] + f[F_BEFORE] - tg0)
        j1 = (1.0 - a) * (f[F_JUMP + 1] + f[F_BEFORE + 1] - tg1)
        f[F_JUMP], f[F_JUMP + 1] = j0, j1
        f[F_SHOWN], f[F_SHOWN + 1] = tg0 + j0, tg1 + j1
        f[F_T] = t
        for i in range(12):
            out[i] = xp[i]
        out[0] = f[F_PDR] + f[F_SHOWN]
        out[1] = f[F_PDR + 1] + f[F_SHOWN + 1]
    return t_pch


# called as pch_advance(x, t, t_end, tau, c, dep, ins) -> t: compiled, or interpreted while
# a child compiles it on a cold cache (auv/jit.py)
pch_advance = BackgroundKernel(_pch_advance, __name__, _rows=_rows)
lyapunov_advance = BackgroundKernel(_lyapunov_advance, __name__, _rows=_rows)
fused_tick = BackgroundKernel(_fused_tick, __name__, _pch_advance=_pch_advance, _rows=_rows)
