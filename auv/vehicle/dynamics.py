"""The chapter-2 dynamics: C(nu), D(nu), g(eta), nu_dot of eq 2.15 and its surface form.

VehicleModel calls these. They are plain Python and import no numba (a process that only
needs the model does not pay its import). The plant's compiled step (plant_sim.integrator) has
its own copy of the arithmetic, operation for operation, tested bit for bit against these
(tests/test_surface.py).
"""
from __future__ import annotations

import math

import numpy as np

from .kinematics import S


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


def damping(D_derivs: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """Quadratic damping D(nu) of eq 2.32: D_ij = -(derivative)_ij |nu_j|."""
    return -D_derivs * np.abs(nu)         # column j times |nu_j|


def restoring(WB: float, rW: np.ndarray, r3: np.ndarray) -> np.ndarray:
    """Restoring vector g(eta) of eq 5.5 (Fossen).

    ``r3`` is the last row of J1: (-s theta, c theta s phi, c theta c phi), so the function
    is defined at every attitude (the plant passes it straight from its quaternion).
    ``WB`` = W - B, ``rW`` = r_g W - r_b B.
    """
    st, ctsf, ctcf = -r3[0], r3[1], r3[2]
    xw, yw, zw = rW[0], rW[1], rW[2]
    return np.array((WB * st, -WB * ctsf, -WB * ctcf, -yw * ctcf + zw * ctsf, zw * st + xw * ctcf,
                     -xw * ctsf - yw * st))


def coriolis_times_nu(M: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """C(nu) nu of eq 2.11 without forming C: [nu2 x a; nu1 x a + nu2 x b], [a; b] = M nu
    (Kirchhoff's equations; tested equal to coriolis(M, nu) @ nu)."""
    Mnu = matvec(M, nu)
    a0, a1, a2, b0, b1, b2 = Mnu[0], Mnu[1], Mnu[2], Mnu[3], Mnu[4], Mnu[5]
    u, v, w, p, q, r = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    return np.array((q * a2 - r * a1, r * a0 - p * a2, p * a1 - q * a0,
                     v * a2 - w * a1 + q * b2 - r * b1, w * a0 - u * a2 + r * b0 - p * b2,
                     u * a1 - v * a0 + p * b1 - q * b0))


def damping_times_nu(D_derivs: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """D(nu) nu of eq 2.32 without forming D."""
    out = np.zeros(6)
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc -= D_derivs[i, j] * abs(nu[j]) * nu[j]
        out[i] = acc
    return out


def relative_velocity(nu: np.ndarray, nu_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(nu_r, nu_c_dot): the velocity relative to a constant irrotational current nu_c (body
    frame, linear part) and the current's body-frame rate of change nu_c_dot = -omega x nu_c."""
    nu_r = nu.copy()
    nu_r[0] -= nu_c[0]
    nu_r[1] -= nu_c[1]
    nu_r[2] -= nu_c[2]
    p, q, r = nu[3], nu[4], nu[5]
    nuc_dot = np.zeros(6)                      # -omega x nu_c
    nuc_dot[0] = -(q * nu_c[2] - r * nu_c[1])
    nuc_dot[1] = -(r * nu_c[0] - p * nu_c[2])
    nuc_dot[2] = -(p * nu_c[1] - q * nu_c[0])
    return nu_r, nuc_dot


def body_accel(M_inv: np.ndarray, M_RB: np.ndarray, M_A: np.ndarray, D_derivs: np.ndarray,
               WB: float, rW: np.ndarray, r3: np.ndarray, nu: np.ndarray, tau: np.ndarray,
               nu_c: np.ndarray) -> np.ndarray:
    """nu_dot of eq 2.15, in Fossen's relative-velocity form for a current nu_c.

    M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g = tau
    with nu_r = nu - [nu_c; 0] and, for a constant irrotational current, nu_c_dot = -w x nu_c.
    With nu_c = 0 this is exactly M nu_dot + C(nu) nu + D(nu) nu + g = tau. ``tau`` already
    includes the bias force J^T b.
    """
    nu_r, nuc_dot = relative_velocity(nu, nu_c)
    rhs = (tau - restoring(WB, rW, r3) - coriolis_times_nu(M_RB, nu)
           - coriolis_times_nu(M_A, nu_r) - damping_times_nu(D_derivs, nu_r) + matvec(M_A, nuc_dot))
    return matvec(M_inv, rhs)


# --- the sea surface (hull partly out of the water) ----------------------------------------------
RHO_AIR_OVER_WATER = 1.2 / 1025.0   # air / sea-water density: the drag of the hull in air
ZETA_WAVE = 0.2     # damping ratio of heave at the waterline, by wave making (see surface_body_accel)


def immersed_fraction(z: float, d: float) -> float:
    """Immersed fraction f of a horizontal circular hull of diameter ``d`` whose axis is at
    depth ``z`` (NED, z = 0 the sea surface, z down).

    The immersed part of the cross-section is a circular segment of height
    h = clip(z + d/2, 0, d). Its central angle theta satisfies cos(theta/2) = 1 - 2h/d, its area
    is (d^2/8)(theta - sin theta), and over the circle's area pi d^2/4:

        f(h) = (theta - sin theta) / (2 pi),   theta = 2 arccos(1 - 2h/d).

    f = 0 in air (z <= -d/2), 1/2 at z = 0, 1 fully submerged (z >= d/2). df/dh is the
    waterline chord over the area, 2 sqrt(h (d - h)) / (pi d^2 / 4): bounded (at most
    4 / (pi d)) and 0 at both ends, so f is C^1; only f'' is unbounded (as 1/sqrt(h)) at
    h = 0 and h = d.
    """
    h = z + 0.5 * d
    if h <= 0.0:
        return 0.0
    if h >= d:
        return 1.0
    theta = 2.0 * math.acos(1.0 - 2.0 * h / d)
    return (theta - math.sin(theta)) / (2.0 * math.pi)


def waterline_breadth_sq(z: float, d: float) -> float:
    """(c / d)^2 of the waterline chord c = 2 sqrt(h (d - h)) of the hull at depth z (see
    ``immersed_fraction``): 4 h (d - h) / d^2, 1 at z = 0, 0 out of the band |z| < d/2."""
    h = z + 0.5 * d
    if h <= 0.0 or h >= d:
        return 0.0
    return 4.0 * h * (d - h) / (d * d)


def wave_heave_damping(B: float, d: float, m33: float, zeta: float = ZETA_WAVE) -> float:
    """d_w0 (N s/m), the wave-making heave damping of the hull half out of the water: the
    damping ratio ``zeta`` against the hydrostatic heave stiffness there, B f_z(0) = 4 B / (pi d)
    (rho g L d), with the heave inertia m33 (m + M_A[2, 2] / 2). See surface_body_accel."""
    return 2.0 * zeta * math.sqrt(4.0 * B / (math.pi * d) * m33)


def surface_body_accel(f: float, d_w: float, M_RB: np.ndarray, M_A: np.ndarray,
                       D_derivs: np.ndarray, W: float, B: float, rgW: np.ndarray, rbB: np.ndarray,
                       eps_air: float, r3: np.ndarray, nu: np.ndarray, tau: np.ndarray,
                       tau_b: np.ndarray, nu_c: np.ndarray) -> np.ndarray:
    """nu_dot of eq 2.15 for a hull that is partly (or wholly) out of the water.

    The hull is a cylinder of diameter d whose axis is at the body origin's depth z. With
    h = clip(z + d/2, 0, d) the immersed height of its circular section, the immersed fraction
    is the circular segment's area over the circle's, f = (theta - sin theta) / (2 pi),
    theta = 2 arccos(1 - 2h/d) (``immersed_fraction``, derived there; 0 <= f < 1 here, the
    caller takes eq 2.15 itself when f = 1). Every term the water makes is taken in proportion
    to the wetted hull:

        (M_RB + f M_A) nu_dot + C_RB(nu) nu
            + f [C_A(nu_r) nu_r + D(nu_r) nu_r - M_A nu_c_dot]      water (current nu_c)
            + eps (1 - f) D(nu) nu                                  air (at rest, no wind)
            + d_w z_dot R^T e_3                                     wave making
            + g_f(eta) = tau + f J(eta)^T b

    - Buoyancy f B (the displaced volume is f times the hull's): g_f is the g(eta) of eq 5.5
      with W - f B and r_g W - r_b f B. The centre of the immersed segment lies on the earth
      vertical through the hull axis (a circle's segment is symmetric about it, at any roll),
      so its shift is parallel to the buoyancy force and adds no moment: r_b is kept, and the
      restoring moment is that of f B at r_b. When f < 1, W > f B: the net vertical force is
      W - f B down, and the roll / pitch stiffness z_b f B shrinks with f.
    - Added mass f M_A (strip-wise: the wetted part carries the fluid), so M = M_RB + f M_A
      changes and is solved here; C_A is linear in M_A, so it is f C_A. The momentum-flux term
      d/dt(f M_A) nu (the slamming force at water entry) is neglected: quasi-steady added mass.
    - Damping f D(nu_r) (quadratic drag of the wetted part), plus the hull's drag in air,
      eps = rho_air / rho_water of D(nu) with the air at rest.
    - The current: its velocity enters only through the wetted terms (nu_r), its bias force
      J^T b (``tau_b``) is f J^T b: a current pushes only on the wet hull.
    - Wave making: a hull moving through the surface radiates waves. Eq 2.32 has no term for it,
      and with the quadratic drag alone a floating hull bobs for minutes (a quadratically
      damped oscillation decays as 1/t, not exponentially). It is a linear damping ``d_w`` of
      the earth-vertical velocity z_dot = e_3^T R nu, applied at the waterline. At low
      frequency the radiation damping of a section grows as the square of its waterline
      breadth c, so d_w = d_w0 (c/d)^2 (``waterline_breadth_sq``: 4 h (d - h) / d^2, smooth
      inside the band, 0 fully submerged and in air). d_w0 (``wave_heave_damping``) is a
      damping ratio ``ZETA_WAVE`` = 0.2 in heave at half immersion, the order of a
      half-immersed circular cylinder's radiation damping at omega^2 R / g ~ 0.4 (Ursell 1949,
      Vugts 1968); it is a modelling choice, not a thesis value.
    - Not modelled: pitch and roll in f (the waterline is taken level with the axis along the
      whole hull, so a floating hull lacks its waterplane pitch stiffness), waves, and the
      thrusters out of the water (``tau`` is applied as commanded).
    At f = 1 and eps (1 - f) = 0 this is body_accel (tested to round-off).
    """
    nu_r, nuc_dot = relative_velocity(nu, nu_c)
    rW = rgW - f * rbB
    water = (coriolis_times_nu(M_A, nu_r) + damping_times_nu(D_derivs, nu_r)
             - matvec(M_A, nuc_dot))
    rhs = (tau + f * tau_b - restoring(W - f * B, rW, r3) - coriolis_times_nu(M_RB, nu)
           - f * water - (eps_air * (1.0 - f)) * damping_times_nu(D_derivs, nu))
    if d_w > 0.0:                              # wave making at the waterline
        z_dot = r3[0] * nu[0] + r3[1] * nu[1] + r3[2] * nu[2]
        for i in range(3):
            rhs[i] -= d_w * z_dot * r3[i]
    return solve(M_RB + f * M_A, rhs)


def solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b by Gaussian elimination with partial pivoting (A small and square). Unlike
    np.linalg.solve it does not raise on a non-finite entry: NaN flows on, and the plant reports
    the divergence as it does for the submerged model."""
    n = b.shape[0]
    a = A.copy()
    x = b.copy()
    for k in range(n):
        piv = k
        for i in range(k + 1, n):
            if abs(a[i, k]) > abs(a[piv, k]):
                piv = i
        if piv != k:
            for j in range(n):
                a[k, j], a[piv, j] = a[piv, j], a[k, j]
            x[k], x[piv] = x[piv], x[k]
        for i in range(k + 1, n):
            m = a[i, k] / a[k, k]
            for j in range(k, n):
                a[i, j] -= m * a[k, j]
            x[i] -= m * x[k]
    for k in range(n - 1, -1, -1):
        acc = x[k]
        for j in range(k + 1, n):
            acc -= a[k, j] * x[j]
        x[k] = acc / a[k, k]
    return x
