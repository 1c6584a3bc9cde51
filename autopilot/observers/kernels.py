"""Compiled kernels of the EKF's covariance algebra: loops on float64 arrays, no I/O.

- ``ekf_nu_terms``: nu_dot (eq 2.15) and the velocity-dependent rows of the Jacobian of the
  EKF's vector field (the kinematic rows, with the trigonometry, come from
  ``ekf.f_and_jacobian``, scalar Python);
- ``ekf_predict``: x' = x + dt f, b' = b (1 - dt / T) and P' = F P F^T + Qc dt with
  F = I + A dt (one Euler step, the bias blocks diagonal);
- ``kf_update``: a Kalman update (Joseph form) with a given H, R diagonal, and a chi-square gate.

Written as short loops on purpose: numba's compile time grows with the number of statements
(about 25 ms each on the 2-core machine), not with trip counts. The PCH, fused and Lyapunov
observers' kernels are in ``predict``.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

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
def ekf_predict(x, P, f, A, dt, bias_rate, Qc_diag, M, M_inv, Dd, F, FP):
    """One Euler step of the EKF over dt, in place: x[:12] += dt f, x[12:] *= 1 - dt / T, the
    angles x[3:6] wrapped, P = F P F^T + Qc dt with F = [[I + A dt, 0], [0, diag(1 - dt / T)]]
    (f, A: the vector field and the kinematic part of its Jacobian at x, ``ekf.f_and_jacobian``
    with full=False, completed here by ``ekf_nu_terms``; F, FP: n x n work)."""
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
    for i in range(n):                                 # F is block diagonal: row i of F has
        lo = 0 if i < nm else i                        # columns lo..hi-1
        hi = nm if i < nm else i + 1
        for l in range(n):
            acc = 0.0
            for j in range(lo, hi):
                acc += F[i, j] * P[j, l]
            FP[i, l] = acc
    for i in range(n):
        for l in range(i, n):
            lo = 0 if l < nm else l
            hi = nm if l < nm else l + 1
            acc = Qc_diag[i] * dt if i == l else 0.0
            for j in range(lo, hi):
                acc += FP[i, j] * F[l, j]
            P[i, l] = acc
            P[l, i] = acc


@njit(cache=True)
def kf_update(x, P, H, R_diag, innov, gate, wrap_lo, wrap_hi, PHt, S, aug, KS):
    """Kalman update of x, P in place with measurement matrix H (m x n), R = diag(R_diag) and
    the innovation; returns the NIS innov^T S^-1 innov, or -NIS (no update) when gate > 0 and
    NIS > gate. S = H P H^T + R; [I, K^T, S^-1 innov] = S^-1 [S, (P H^T)^T, innov] by
    Gauss-Jordan elimination (S is symmetric positive definite: no pivoting). P is updated in
    the Joseph form, expanded: (I - K H) P (I - K H)^T + K R K^T = P - K (P H^T)^T - (P H^T) K^T
    + K S K^T. x[wrap_lo:wrap_hi] are angles, wrapped after the update. Work arrays (no
    allocation here): PHt, KS n x m; S m x m; aug m x (m + n + 1)."""
    m, n = H.shape
    for i in range(n):
        for c in range(m):
            acc = 0.0
            for j in range(n):
                acc += P[i, j] * H[c, j]
            PHt[i, c] = acc
    for a in range(m):                                 # aug = [S | (P H^T)^T | innov]
        for c in range(m):
            acc = R_diag[a] if a == c else 0.0
            for j in range(n):
                acc += H[a, j] * PHt[j, c]
            S[a, c] = acc
            aug[a, c] = acc
        for i in range(n):
            aug[a, m + i] = PHt[i, a]
        aug[a, m + n] = innov[a]
    w = m + n + 1
    for c in range(m):
        d = aug[c, c]
        for j in range(w):
            aug[c, j] /= d
        for i in range(m):
            if i != c:
                fct = aug[i, c]
                for j in range(w):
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
    for i in range(n):
        for j in range(i, n):
            acc = P[i, j]
            for c in range(m):
                acc += -aug[c, m + i] * PHt[j, c] - PHt[i, c] * aug[c, m + j] + KS[i, c] * aug[c, m + j]
            P[i, j] = acc
            P[j, i] = acc
    return nis
