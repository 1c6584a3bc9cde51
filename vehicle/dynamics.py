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
    nu_r[:3] -= nu_c
    nuc_dot = np.zeros(6)
    nuc_dot[:3] = -np.cross(nu[3:], nu_c)
    rhs = (tau - restoring(WB, rW, r3) - matvec(coriolis(M_RB, nu), nu)
           - matvec(coriolis(M_A, nu_r) + damping(D_derivs, nu_r), nu_r) + matvec(M_A, nuc_dot))
    return matvec(M_inv, rhs)
