"""Fixed-step RK4 of the plant state, compiled with numba.

State layout x = [p_n (3, m, NED), q (4, unit quaternion body->NED), nu (6, body), f (n_thr, N)].
The attitude is a quaternion, so the plant never meets the Euler singularity at theta = +-90deg.
Inputs are held constant over a step (zero-order hold); the bias b and the current are too.

The sea surface is at z = 0. While the hull is fully submerged (z >= d/2, d the hull diameter)
the derivative is eq 2.15 exactly as it always was (one comparison more per evaluation); above
that, buoyancy, added mass, damping and the current's bias fade with the immersed fraction of
the hull and a wave-making heave damping acts at the waterline
(``vehicle.dynamics.surface_body_accel``), so the vehicle breaches, falls back and floats.

The constant parameters travel as one packed float array ``P`` (see ``pack_params``): a
compiled function's call overhead grows with its argument count, and the plant is called
200 times per simulated second.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from vehicle.dynamics import (RHO_AIR_OVER_WATER, body_accel, immersed_fraction, matvec,
                               surface_body_accel, wave_heave_damping, waterline_breadth_sq)
from vehicle.kinematics import J2, quat_dot, quat_to_euler, quat_to_R
from vehicle.model import VehicleModel

# P layout: M_inv(36) M_RB(36) M_A(36) D_derivs(36) WB(1) rW(3) ideal(1) f_min f_max T_lag(3) n_thr(1)
#           surface: d(1) W(1) B(1) r_g W(3) r_b B(3) rho_air/rho_water(1) d_w0(1), then B_T(6*n)
_SURF = 36 * 4 + 1 + 3 + 1 + 3 + 1
_HDR = _SURF + 11


def pack_params(model: VehicleModel, ideal: bool) -> np.ndarray:
    p = model.params
    thr = p.thrusters
    B_T = np.zeros((6, 0)) if ideal else thr.B_T
    return np.concatenate([
        model.M_inv.ravel(), model.M_RB.ravel(), model.M_A.ravel(), p.D_derivs.ravel(),
        [model.WB], model.rW, [1.0 if ideal else 0.0], [thr.f_min, thr.f_max, thr.time_constant],
        [float(B_T.shape[1])],
        [p.hull_diameter, p.W, p.B], p.r_g * p.W, p.r_b * p.B, [RHO_AIR_OVER_WATER],
        [wave_heave_damping(p.B, p.hull_diameter, model.M_RB[2, 2] + 0.5 * model.M_A[2, 2])],
        B_T.ravel(),
    ])


@njit(cache=True)
def _sat(u, f_min, f_max):
    return np.minimum(np.maximum(u, f_min), f_max)


@njit(cache=True)
def applied_tau(x: np.ndarray, u: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Generalised force of the actuators: tau = u (ideal 6-DOF) or B_T f (thrusters)."""
    if P[148] != 0.0:
        return u.copy()
    f_min, f_max, T_lag = P[149], P[150], P[151]
    n = int(P[152])
    B_T = P[_HDR:_HDR + 6 * n].reshape((6, n))
    if T_lag > 0.0:
        return matvec(B_T, x[13:])
    return matvec(B_T, _sat(u, f_min, f_max))


@njit(cache=True)
def plant_deriv(x: np.ndarray, u: np.ndarray, b: np.ndarray, V_c: np.ndarray,
                P: np.ndarray) -> np.ndarray:
    M_inv = P[0:36].reshape((6, 6))
    M_RB = P[36:72].reshape((6, 6))
    M_A = P[72:108].reshape((6, 6))
    D_derivs = P[108:144].reshape((6, 6))
    WB, rW = P[144], P[145:148]
    q = x[3:7] / np.sqrt(np.sum(x[3:7] ** 2))
    nu = x[7:13]
    R = quat_to_R(q)
    dx = np.zeros(x.shape[0])
    dx[0:3] = matvec(R, nu[:3])                            # eq 2.2
    dx[3:7] = quat_dot(q, nu[3:])
    tau = applied_tau(x, u, P)
    if P[148] == 0.0 and P[151] > 0.0:                     # first-order thruster lag
        dx[13:] = (_sat(u, P[149], P[150]) - x[13:]) / P[151]
    nu_c = matvec(R.T, V_c)                                # body-frame current
    r3 = np.ascontiguousarray(R[2])
    if x[2] < 0.5 * P[_SURF]:                              # hull at or above the surface
        dx[7:13] = _surface_accel(x[2], q, R, r3, nu, tau, b, nu_c, P)
    else:                                                  # fully submerged (or NaN): eq 2.15
        tau[:3] += matvec(R.T, b[:3])                      # J^T b (see vehicle.model)
        if b[3] != 0.0 or b[4] != 0.0 or b[5] != 0.0:
            tau[3:] += matvec(J2(quat_to_euler(q)).T, b[3:])
        dx[7:13] = body_accel(M_inv, M_RB, M_A, D_derivs, WB, rW, r3, nu, tau, nu_c)
    return dx


@njit(cache=True)
def _surface_accel(z, q, R, r3, nu, tau, b, nu_c, P):
    """nu_dot with the hull partly out of the water (see vehicle.dynamics.surface_body_accel)."""
    tau_b = np.zeros(6)                                    # J^T b, scaled there by f
    tau_b[:3] = matvec(R.T, b[:3])
    if b[3] != 0.0 or b[4] != 0.0 or b[5] != 0.0:
        tau_b[3:] = matvec(J2(quat_to_euler(q)).T, b[3:])
    k = _SURF
    d = P[k]
    return surface_body_accel(immersed_fraction(z, d), P[k + 10] * waterline_breadth_sq(z, d),
                              P[36:72].reshape((6, 6)), P[72:108].reshape((6, 6)),
                              P[108:144].reshape((6, 6)), P[k + 1], P[k + 2], P[k + 3:k + 6],
                              P[k + 6:k + 9], P[k + 9], r3, nu, tau, tau_b, nu_c)


@njit(cache=True)
def rk4_step(x: np.ndarray, h: float, u: np.ndarray, b: np.ndarray, V_c: np.ndarray,
             P: np.ndarray) -> np.ndarray:
    """One classical RK4 step of length h; the quaternion is renormalised afterwards."""
    for i in range(u.shape[0]):
        if not np.isfinite(u[i]):
            raise ValueError("command contains NaN or inf")
    k1 = plant_deriv(x, u, b, V_c, P)
    k2 = plant_deriv(x + 0.5 * h * k1, u, b, V_c, P)
    k3 = plant_deriv(x + 0.5 * h * k2, u, b, V_c, P)
    k4 = plant_deriv(x + h * k3, u, b, V_c, P)
    xn = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    xn[3:7] /= np.sqrt(np.sum(xn[3:7] ** 2))
    if P[148] == 0.0 and P[151] <= 0.0:                    # ideal thrusters: state = saturated command
        xn[13:] = _sat(u, P[149], P[150])
    return xn
