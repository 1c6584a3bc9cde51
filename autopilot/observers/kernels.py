"""Compiled kernels of the EKF's covariance algebra: loops on float64 arrays, no I/O.

- ``ekf_field``: the EKF's vector field (eqs 2.14-2.15) up to tau - g(eta) and the kinematic
  rows of its Jacobian, with the trigonometry (``ekf.f_and_jacobian`` documents the terms);
- ``ekf_nu_terms``: nu_dot (eq 2.15) and the velocity-dependent rows of that Jacobian;
- ``ekf_predict``: both, then x' = x + dt f, b' = b (1 - dt / T) and P' = F P F^T + Qc dt with
  F = I + A dt (one Euler step, the bias blocks diagonal), summing over F's non-zero columns;
- ``kf_update``: a Kalman update (Joseph form) for a measurement matrix of ones (each row
  selects one or two states: the INS, depth and fix channels), R diagonal, a chi-square gate.

The products with the zeros these skip are exact zeros, so the sums are those over the full
rows, bit for bit, for finite entries.

The EKF calls them as ``predict_step``, ``ins_update_step`` and ``update_step``: on a cold
numba cache each runs as its own Python code while a child process compiles it
(``auv/jit.py``), instead of the first update waiting for the compiles (about 4 s).

Written as short loops on purpose: numba's compile time grows with the number of statements
(about 25 ms each on the 2-core machine), not with trip counts. The PCH, fused and Lyapunov
observers' kernels are in ``predict``.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.kernel_terms import J1_rows
from auv.jit import BackgroundKernel

# the non-zero columns of each row of F = I + A dt (12 x 12 block), ascending, -1 padded: the
# diagonal and the entries ekf_field (rows 0-5) and ekf_nu_terms (rows 6-11: columns 3, 4, 6-11)
# write
_F_ROWS = [(0, 3, 4, 5, 6, 7, 8), (1, 3, 4, 5, 6, 7, 8), (2, 3, 4, 6, 7, 8), (3, 4, 9, 10, 11),
           (3, 4, 10, 11), (3, 4, 5, 10, 11)] + [(3, 4, 6, 7, 8, 9, 10, 11)] * 6
F_COLS = np.full((12, 8), -1, dtype=np.int64)
for _i, _cols in enumerate(_F_ROWS):
    F_COLS[_i, :len(_cols)] = _cols


@njit(cache=True)
def ekf_field(x, tau, WB, rW, f, A):
    """f = [J(eta) nu; tau - g(eta)] and the kinematic rows of A = df/dx (rows 0-5; rows 6-11
    hold dg/d(phi, theta) in columns 3-4), everything else of A zero, at x = [eta, nu]:
    ``ekf.f_and_jacobian`` with full=False (its docstring gives the terms), the same
    expressions in the same order."""
    phi, th, psi, u, v, w, p, q, r = x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11]
    cf, sf, ct, st, cp, sp, tt = (math.cos(phi), math.sin(phi), math.cos(th), math.sin(th),
                                  math.cos(psi), math.sin(psi), math.tan(th))
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = J1_rows(cf, sf, ct, st, cp, sp)
    j01, j02, j21, j22 = sf * tt, cf * tt, sf / ct, cf / ct
    n0 = r00 * u + r01 * v + r02 * w
    n1 = r10 * u + r11 * v + r12 * w
    n2 = r20 * u + r21 * v + r22 * w
    sc2 = (sf * q + cf * r) / (ct * ct)
    k0, k1, k2 = cf * w + sf * v, -sf * u, -cf * u
    xw, yw, zw = rW[0], rW[1], rW[2]
    ctsf, ctcf = ct * sf, ct * cf
    f[0], f[1], f[2] = n0, n1, n2
    f[3], f[4], f[5] = p + j01 * q + j02 * r, cf * q - sf * r, j21 * q + j22 * r
    f[6], f[7], f[8] = tau[0] - WB * st, tau[1] + WB * ctsf, tau[2] + WB * ctcf
    f[9] = tau[3] - (-yw * ctcf + zw * ctsf)
    f[10] = tau[4] - (zw * st + xw * ctcf)
    f[11] = tau[5] - (-xw * ctsf - yw * st)
    A[:, :] = 0.0
    A[0, 3], A[0, 4], A[0, 5] = r01 * -w + r02 * v, r00 * k0 + r01 * k1 + r02 * k2, -n1
    A[0, 6], A[0, 7], A[0, 8] = r00, r01, r02
    A[1, 3], A[1, 4], A[1, 5] = r11 * -w + r12 * v, r10 * k0 + r11 * k1 + r12 * k2, n0
    A[1, 6], A[1, 7], A[1, 8] = r10, r11, r12
    A[2, 3], A[2, 4] = r21 * -w + r22 * v, r20 * k0 + r21 * k1 + r22 * k2
    A[2, 6], A[2, 7], A[2, 8] = r20, r21, r22
    A[3, 3], A[3, 4], A[3, 9], A[3, 10], A[3, 11] = cf * tt * q - sf * tt * r, sc2, 1.0, j01, j02
    A[4, 3], A[4, 10], A[4, 11] = -sf * q - cf * r, cf, -sf
    A[5, 3], A[5, 4], A[5, 10], A[5, 11] = cf / ct * q - sf / ct * r, sc2 * st, j21, j22
    A[6, 4] = WB * ct                                   # dg/d(phi, theta) (eq 5.5)
    A[7, 3], A[7, 4] = -WB * ctcf, WB * st * sf
    A[8, 3], A[8, 4] = WB * ctsf, WB * st * cf
    A[9, 3], A[9, 4] = yw * ctsf + zw * ctcf, yw * st * cf - zw * st * sf
    A[10, 3], A[10, 4] = -xw * ctsf, zw * ct - xw * st * cf
    A[11, 3], A[11, 4] = -xw * ctcf, xw * st * sf - yw * ct


@njit(cache=True)
def ekf_nu_terms(x, f, A, M, M_inv, Dd):
    """Complete the EKF's vector field f and its Jacobian A (12 x 12) at x = [eta, nu]
    (``ekf.f_and_jacobian``): on entry f[6:] = tau - g(eta) and A[6:, 3:5] = dg/d(phi, theta);
    on return f[6:] = M^-1 (tau - g - C(nu) nu - D(nu) nu) (eq 2.15), A[6:, 3:5] =
    -M^-1 dg/d(phi, theta) and A[6:, 6:] = -M^-1 (dc/dnu + dd/dnu), with c = C(nu) nu =
    [nu2 x a; nu1 x a + nu2 x b], [a; b] = M nu (eq 2.11): column j of dc/dnu is
    [nu2 x M_1[:, j]; nu1 x M_1[:, j] + nu2 x M_2[:, j]] plus the -S(a) E2 (rows 0-2), -S(a) E1
    and -S(b) E2 (rows 3-5) blocks (M_1, M_2 the upper / lower rows of M); d = D(nu) nu
    (eq 2.32): d_i = -sum_j D_ij |nu_j| nu_j, dd_i/dnu_j = -2 D_ij |nu_j|."""
    G = np.zeros((6, 8))                               # [dg/d(phi, theta), dc/dnu + dd/dnu]
    a = np.zeros(6)                                    # [a; b] = M nu
    for i in range(6):
        for j in range(6):
            a[i] += M[i, j] * x[6 + j]
        G[i, 0], G[i, 1] = A[6 + i, 3], A[6 + i, 4]
    for k in range(3):
        k1, k2 = (k + 1) % 3, (k + 2) % 3
        for j in range(6):
            G[k, 2 + j] = x[9 + k1] * M[k2, j] - x[9 + k2] * M[k1, j]
            G[3 + k, 2 + j] = (x[6 + k1] * M[k2, j] - x[6 + k2] * M[k1, j]
                               + x[9 + k1] * M[3 + k2, j] - x[9 + k2] * M[3 + k1, j])
        G[k, 5 + k1] += a[k2]                          # -S(a) E2: -S(a)[k, k1] = a[k2]
        G[k, 5 + k2] -= a[k1]
        G[3 + k, 2 + k1] += a[k2]                      # -S(a) E1
        G[3 + k, 2 + k2] -= a[k1]
        G[3 + k, 5 + k1] += a[3 + k2]                  # -S(b) E2
        G[3 + k, 5 + k2] -= a[3 + k1]
    rhs = np.zeros(6)                                  # tau - g - C nu - D nu
    for k in range(3):
        k1, k2 = (k + 1) % 3, (k + 2) % 3
        rhs[k] = f[6 + k] - (x[9 + k1] * a[k2] - x[9 + k2] * a[k1])
        rhs[3 + k] = f[9 + k] - (x[6 + k1] * a[k2] - x[6 + k2] * a[k1] + x[9 + k1] * a[3 + k2]
                                 - x[9 + k2] * a[3 + k1])
    for i in range(6):
        for j in range(6):
            nu_j = x[6 + j]
            G[i, 2 + j] -= 2.0 * Dd[i, j] * abs(nu_j)
            rhs[i] += Dd[i, j] * abs(nu_j) * nu_j
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += M_inv[i, j] * rhs[j]
        f[6 + i] = acc
        for j in range(8):
            acc = 0.0
            for l in range(6):
                acc -= M_inv[i, l] * G[l, j]
            A[6 + i, 3 + j if j < 2 else 4 + j] = acc


@njit(cache=True)
def ekf_predict(x, P, tau, dt, bias_rate, Qc_diag, WB, rW, M, M_inv, Dd, F_cols, f, A, F, FP):
    """One Euler step of the EKF over dt, in place: f, A of ``ekf_field`` and ``ekf_nu_terms``
    at x (into the work arrays f (12), A (12 x 12)), then x[:12] += dt f, x[12:] *= 1 - dt / T,
    the angles x[3:6] wrapped, P = F P F^T + Qc dt with F = [[I + A dt, 0], [0, diag(1 - dt /
    T)]] (F, FP: n x n work; F_cols: the non-zero columns of F's rows, ``F_COLS``)."""
    ekf_field(x, tau, WB, rW, f, A)
    ekf_nu_terms(x, f, A, M, M_inv, Dd)
    n, nm = x.shape[0], A.shape[0]
    F[:, :] = 0.0
    for i in range(n):
        if i < nm:
            for j in range(nm):
                F[i, j] = A[i, j] * dt
            F[i, i] += 1.0
            x[i] += dt * f[i]
        else:
            F[i, i] = 1.0 - bias_rate[i - nm] * dt
            x[i] *= F[i, i]
    for i in range(3, 6):
        x[i] = math.atan2(math.sin(x[i]), math.cos(x[i]))
    kmax = F_cols.shape[1]
    for i in range(n):                                 # FP = F P over row i's non-zero columns
        for l in range(n):
            acc = 0.0
            if i < nm:
                for c in range(kmax):
                    j = F_cols[i, c]
                    if j < 0:
                        break
                    acc += F[i, j] * P[j, l]
            else:
                acc += F[i, i] * P[i, l]
            FP[i, l] = acc
    for i in range(n):
        for l in range(i, n):
            acc = Qc_diag[i] * dt if i == l else 0.0
            if l < nm:
                for c in range(kmax):
                    j = F_cols[l, c]
                    if j < 0:
                        break
                    acc += FP[i, j] * F[l, j]
            else:
                acc += FP[i, l] * F[l, l]
            P[i, l] = acc
            P[l, i] = acc


@njit(cache=True)
def kf_update(x, P, H_cols, R_diag, innov, gate, wrap_lo, wrap_hi, PHt, S, aug, KS):
    """Kalman update of x, P in place with the measurement matrix H (m x n) whose row a is one
    at the states ``H_cols[a]`` (ascending, -1 padded) and zero elsewhere, R = diag(R_diag) and
    the innovation; returns the NIS innov^T S^-1 innov, or -NIS (no update) when gate > 0 and
    NIS > gate. S = H P H^T + R; [I, K^T, S^-1 innov] = S^-1 [S, (P H^T)^T, innov] by
    Gauss-Jordan elimination (S is symmetric positive definite: no pivoting). P is updated in
    the Joseph form, expanded: (I - K H) P (I - K H)^T + K R K^T = P - K (P H^T)^T - (P H^T) K^T
    + K S K^T. x[wrap_lo:wrap_hi] are angles, wrapped after the update. Work arrays (no
    allocation here): PHt, KS n x m; S m x m; aug m x (m + n + 1)."""
    m, kmax = H_cols.shape
    n = x.shape[0]
    for i in range(n):
        for c in range(m):
            acc = 0.0
            for k in range(kmax):
                j = H_cols[c, k]
                if j < 0:
                    break
                acc += P[i, j]
            PHt[i, c] = acc
    for a in range(m):                                 # aug = [S | (P H^T)^T | innov]
        for c in range(m):
            acc = R_diag[a] if a == c else 0.0
            for k in range(kmax):
                j = H_cols[a, k]
                if j < 0:
                    break
                acc += PHt[j, c]
            S[a, c] = acc
            aug[a, c] = acc
        for i in range(n):
            aug[a, m + i] = PHt[i, a]
        aug[a, m + n] = innov[a]
    w = m + n + 1
    for c in range(m):                                 # (columns left of c are done: unread)
        d = aug[c, c]
        for j in range(c, w):
            aug[c, j] /= d
        for i in range(m):
            if i != c:
                fct = aug[i, c]
                for j in range(c, w):
                    aug[i, j] -= fct * aug[c, j]
    nis = 0.0
    for a in range(m):
        nis += innov[a] * aug[a, w - 1]
    if gate > 0.0 and nis > gate:
        return -nis
    for i in range(n):                                 # K[i, c] = aug[c, m + i]
        for c in range(m):
            x[i] += aug[c, m + i] * innov[c]
            acc = 0.0
            for a in range(m):
                acc += aug[a, m + i] * S[a, c]
            KS[i, c] = acc
    for i in range(wrap_lo, wrap_hi):
        x[i] = math.atan2(math.sin(x[i]), math.cos(x[i]))
    K = aug[:, m:m + n].T                              # K (n x m), a view: K[i, c] = aug[c, m + i]
    for i in range(n):
        for j in range(i, n):
            acc = P[i, j]
            for c in range(m):
                acc += -K[i, c] * PHt[j, c] - PHt[i, c] * K[j, c] + KS[i, c] * K[j, c]
            P[i, j] = acc
            P[j, i] = acc
    return nis


@njit(cache=True)
def ekf_ins_update(x, P, euler, omega, velocity, H_cols, R_diag, innov, PHt, S, aug, KS):
    """The EKF's INS update: the innovation z - H x of z = [euler, omega, velocity] against
    [eta2 + b_att, nu2, nu1 + b_vel], its attitude part wrapped to (-pi, pi], into ``innov``
    (9), then ``kf_update`` (no gate); returns the NIS."""
    for i in range(3):
        d = euler[i] - (x[3 + i] + x[12 + i])
        innov[i] = math.atan2(math.sin(d), math.cos(d))
    for i in range(3):
        innov[3 + i] = omega[i] - x[9 + i]
    for i in range(3):
        innov[6 + i] = velocity[i] - (x[6 + i] + x[15 + i])
    return kf_update(x, P, H_cols, R_diag, innov, 0.0, 3, 6, PHt, S, aug, KS)


# what the EKF calls (auv/jit.py: interpreted on a cold cache while a child compiles)
predict_step = BackgroundKernel(ekf_predict, __name__, ekf_field=ekf_field, ekf_nu_terms=ekf_nu_terms,
                                J1_rows=J1_rows)
ins_update_step = BackgroundKernel(ekf_ins_update, __name__, kf_update=kf_update)
update_step = BackgroundKernel(kf_update, __name__)
