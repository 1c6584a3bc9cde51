"""Compiled kernels of the chapter-2 dynamics; VehicleModel and the plant both call these.

One implementation of each equation, compiled with numba so that the plant integrator
(4 evaluations per RK4 step at 200 Hz) and the controllers share the same code.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .kinematics import S


@njit(cache=True)
def matvec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A @ x as a plain loop (faster than a BLAS call for 3x3 and 6x6)."""
    n, m = A.shape
    out = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for j in range(m):
            acc += A[i, j] * x[j]
        out[i] = acc
    return out


@njit(cache=True)
def coriolis(M: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """C(nu) of eq 2.11 for a 6x6 inertia M (linear in M: C(M_RB + M_A) = C_RB + C_A)."""
    Mnu = matvec(M, nu)
    Sa = S(Mnu[:3])     # M11 nu1 + M12 nu2
    Sb = S(Mnu[3:])     # M21 nu1 + M22 nu2
    C = np.zeros((6, 6))
    C[:3, 3:] = -Sa
    C[3:, :3] = -Sa
    C[3:, 3:] = -Sb
    return C


@njit(cache=True)
def damping(D_derivs: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """Quadratic damping D(nu) of eq 2.32: D_ij = -(derivative)_ij |nu_j|."""
    D = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            D[i, j] = -D_derivs[i, j] * abs(nu[j])
    return D


@njit(cache=True)
def restoring(WB: float, rW: np.ndarray, r3: np.ndarray) -> np.ndarray:
    """Restoring vector g(eta) of eq 5.5 (Fossen).

    ``r3`` is the last row of J1: (-s theta, c theta s phi, c theta c phi), so the function
    is defined at every attitude (the plant passes it straight from its quaternion).
    ``WB`` = W - B, ``rW`` = r_g W - r_b B.
    """
    st, ctsf, ctcf = -r3[0], r3[1], r3[2]
    xw, yw, zw = rW[0], rW[1], rW[2]
    g = np.empty(6)
    g[0] = WB * st
    g[1] = -WB * ctsf
    g[2] = -WB * ctcf
    g[3] = -yw * ctcf + zw * ctsf
    g[4] = zw * st + xw * ctcf
    g[5] = -xw * ctsf - yw * st
    return g


@njit(cache=True)
def coriolis_times_nu(M: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """C(nu) nu of eq 2.11 without forming C: [nu2 x a; nu1 x a + nu2 x b], [a; b] = M nu
    (Kirchhoff's equations; tested equal to coriolis(M, nu) @ nu)."""
    Mnu = matvec(M, nu)
    a0, a1, a2, b0, b1, b2 = Mnu[0], Mnu[1], Mnu[2], Mnu[3], Mnu[4], Mnu[5]
    u, v, w, p, q, r = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    out = np.empty(6)
    out[0] = q * a2 - r * a1
    out[1] = r * a0 - p * a2
    out[2] = p * a1 - q * a0
    out[3] = v * a2 - w * a1 + q * b2 - r * b1
    out[4] = w * a0 - u * a2 + r * b0 - p * b2
    out[5] = u * a1 - v * a0 + p * b1 - q * b0
    return out


@njit(cache=True)
def damping_times_nu(D_derivs: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """D(nu) nu of eq 2.32 without forming D."""
    out = np.zeros(6)
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc -= D_derivs[i, j] * abs(nu[j]) * nu[j]
        out[i] = acc
    return out


@njit(cache=True)
def body_accel(M_inv: np.ndarray, M_RB: np.ndarray, M_A: np.ndarray, D_derivs: np.ndarray,
               WB: float, rW: np.ndarray, r3: np.ndarray, nu: np.ndarray, tau: np.ndarray,
               nu_c: np.ndarray) -> np.ndarray:
    """nu_dot of eq 2.15, in Fossen's relative-velocity form for a current nu_c.

    M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g = tau
    with nu_r = nu - [nu_c; 0] and, for a constant irrotational current, nu_c_dot = -w x nu_c.
    With nu_c = 0 this is exactly M nu_dot + C(nu) nu + D(nu) nu + g = tau. ``tau`` already
    includes the bias force J^T b.
    """
    nu_r = nu.copy()
    nu_r[0] -= nu_c[0]
    nu_r[1] -= nu_c[1]
    nu_r[2] -= nu_c[2]
    p, q, r = nu[3], nu[4], nu[5]
    nuc_dot = np.zeros(6)                      # -omega x nu_c
    nuc_dot[0] = -(q * nu_c[2] - r * nu_c[1])
    nuc_dot[1] = -(r * nu_c[0] - p * nu_c[2])
    nuc_dot[2] = -(p * nu_c[1] - q * nu_c[0])
    rhs = (tau - restoring(WB, rW, r3) - coriolis_times_nu(M_RB, nu)
           - coriolis_times_nu(M_A, nu_r) - damping_times_nu(D_derivs, nu_r) + matvec(M_A, nuc_dot))
    return matvec(M_inv, rhs)
