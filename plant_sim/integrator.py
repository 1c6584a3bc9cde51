"""Fixed-step RK4 of the plant state, compiled with numba.

State layout x = [p_n (3, m, NED), q (4, unit quaternion body->NED), nu (6, body), f (n_thr, N)].
The attitude is a quaternion, so the plant never meets the Euler singularity at theta = +-90deg.
Inputs are held constant over a step (zero-order hold); the bias b and the current are too.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from vehicle.dynamics import body_accel, matvec
from vehicle.kinematics import J2, quat_dot, quat_to_euler, quat_to_R


@njit(cache=True)
def applied_tau(x: np.ndarray, u: np.ndarray, ideal: bool, B_T: np.ndarray, f_min: float,
                f_max: float, T_lag: float) -> np.ndarray:
    """Generalised force of the actuators: tau = u (ideal 6-DOF) or B_T f (thrusters)."""
    if ideal:
        return u.copy()
    if T_lag > 0.0:
        return matvec(B_T, x[13:])
    return matvec(B_T, np.minimum(np.maximum(u, f_min), f_max))


@njit(cache=True)
def plant_deriv(x, u, ideal, B_T, f_min, f_max, T_lag, b, V_c,
                M_inv, M_RB, M_A, D_derivs, WB, rW):
    q = x[3:7] / np.sqrt(np.sum(x[3:7] ** 2))
    nu = x[7:13]
    R = quat_to_R(q)
    dx = np.zeros(x.shape[0])
    dx[0:3] = matvec(R, nu[:3])                                   # eq 2.2
    dx[3:7] = quat_dot(q, nu[3:])
    tau = applied_tau(x, u, ideal, B_T, f_min, f_max, T_lag)
    if not ideal and T_lag > 0.0:                          # first-order thruster lag
        dx[13:] = (np.minimum(np.maximum(u, f_min), f_max) - x[13:]) / T_lag
    tau[:3] += matvec(R.T, b[:3])                                 # J^T b (see vehicle.model)
    if b[3] != 0.0 or b[4] != 0.0 or b[5] != 0.0:
        tau[3:] += matvec(J2(quat_to_euler(q)).T, b[3:])
    nu_c = matvec(R.T, V_c)                                       # body-frame current
    r3 = np.ascontiguousarray(R[2])
    dx[7:13] = body_accel(M_inv, M_RB, M_A, D_derivs, WB, rW, r3, nu, tau, nu_c)
    return dx


@njit(cache=True)
def rk4_step(x, h, u, ideal, B_T, f_min, f_max, T_lag, b, V_c,
             M_inv, M_RB, M_A, D_derivs, WB, rW):
    """One classical RK4 step of length h; the quaternion is renormalised afterwards."""
    for i in range(u.shape[0]):
        if not np.isfinite(u[i]):
            raise ValueError("command contains NaN or inf")
    k1 = plant_deriv(x, u, ideal, B_T, f_min, f_max, T_lag, b, V_c, M_inv, M_RB, M_A, D_derivs, WB, rW)
    k2 = plant_deriv(x + 0.5 * h * k1, u, ideal, B_T, f_min, f_max, T_lag, b, V_c,
                     M_inv, M_RB, M_A, D_derivs, WB, rW)
    k3 = plant_deriv(x + 0.5 * h * k2, u, ideal, B_T, f_min, f_max, T_lag, b, V_c,
                     M_inv, M_RB, M_A, D_derivs, WB, rW)
    k4 = plant_deriv(x + h * k3, u, ideal, B_T, f_min, f_max, T_lag, b, V_c,
                     M_inv, M_RB, M_A, D_derivs, WB, rW)
    xn = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    xn[3:7] /= np.sqrt(np.sum(xn[3:7] ** 2))
    if not ideal and T_lag <= 0.0:                         # ideal thrusters: state = saturated command
        xn[13:] = np.minimum(np.maximum(u, f_min), f_max)
    return xn
