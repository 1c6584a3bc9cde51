"""Rigid-body kinematics: Euler-angle transforms (eqs 2.2-2.5) and unit quaternions.

Euler angles are ZYX (roll phi, pitch theta, yaw psi), Fossen's convention. Quaternions
are scalar-first ``[q0, q1, q2, q3]`` and rotate body vectors into NED: ``v_n = R(q) v_b``.
They take and return plain numpy float arrays. They are plain Python and import no numba
(a process that only needs the model does not pay its import): the compiled kernels
(plant_sim.integrator, the autopilot's) carry their own copy of the arithmetic.
"""
from __future__ import annotations

import math

import numpy as np


def S(lam: np.ndarray) -> np.ndarray:
    """Skew-symmetric cross-product matrix S(lambda), eq 2.9: S(a) b = a x b."""
    return np.array(((0.0, -lam[2], lam[1]), (lam[2], 0.0, -lam[0]), (-lam[1], lam[0], 0.0)))


def J1_rows(cf: float, sf: float, ct: float, st: float, cp: float, sp: float) -> tuple:
    """J1(eta2) of eq 2.3 (the rotation body -> NED), row-major, from the angles' cos / sin."""
    return (cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st,
            sp * ct, cp * cf + sf * st * sp, -cp * sf + sp * cf * st,
            -st, ct * sf, cf * ct)


def J1(eta2: np.ndarray) -> np.ndarray:
    """Linear-velocity transform body -> NED, eq 2.3 (a rotation matrix)."""
    cf, sf = math.cos(eta2[0]), math.sin(eta2[0])
    ct, st = math.cos(eta2[1]), math.sin(eta2[1])
    cp, sp = math.cos(eta2[2]), math.sin(eta2[2])
    return np.array(((cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st),
                     (sp * ct, cp * cf + sf * st * sp, -cp * sf + sp * cf * st),
                     (-st, ct * sf, cf * ct)))


def J2(eta2: np.ndarray) -> np.ndarray:
    """Angular-velocity transform body rates -> Euler rates, eq 2.5.

    Erratum: the printed last row ``[0, cphi/ctheta, cphi/ctheta]`` is corrected to
    ``[0, sphi/ctheta, cphi/ctheta]``. Singular at theta = +-pi/2.
    """
    cf, sf = math.cos(eta2[0]), math.sin(eta2[0])
    ct, tt = math.cos(eta2[1]), math.tan(eta2[1])
    return np.array(((1.0, sf * tt, cf * tt), (0.0, cf, -sf), (0.0, sf / ct, cf / ct)))


def J2_inv(eta2: np.ndarray) -> np.ndarray:
    """Closed-form inverse of J2 (Euler rates -> body rates); defined for every angle."""
    cf, sf = math.cos(eta2[0]), math.sin(eta2[0])
    ct, st = math.cos(eta2[1]), math.sin(eta2[1])
    return np.array(((1.0, 0.0, -st), (0.0, cf, ct * sf), (0.0, -sf, ct * cf)))


def J(eta: np.ndarray) -> np.ndarray:
    """Full kinematic transform eta_dot = J(eta) nu (eq 2.14; eq 4.3 with the missing nu)."""
    out = np.zeros((6, 6))
    out[:3, :3] = J1(eta[3:6])
    out[3:, 3:] = J2(eta[3:6])
    return out


def J_inv(eta: np.ndarray) -> np.ndarray:
    """Inverse of J(eta): J1 transposed and the closed-form inverse of J2."""
    out = np.zeros((6, 6))
    out[:3, :3] = J1(eta[3:6]).T
    out[3:, 3:] = J2_inv(eta[3:6])
    return out


def quat_from_euler(eta2: np.ndarray) -> np.ndarray:
    """Unit quaternion of the ZYX Euler angles (phi, theta, psi)."""
    cf, sf = math.cos(0.5 * eta2[0]), math.sin(0.5 * eta2[0])
    ct, st = math.cos(0.5 * eta2[1]), math.sin(0.5 * eta2[1])
    cp, sp = math.cos(0.5 * eta2[2]), math.sin(0.5 * eta2[2])
    return np.array((cf * ct * cp + sf * st * sp, sf * ct * cp - cf * st * sp,
                     cf * st * cp + sf * ct * sp, cf * ct * sp - sf * st * cp))


def quat_to_R(q: np.ndarray) -> np.ndarray:
    """Rotation matrix body -> NED of a unit quaternion (equals J1 of its Euler angles)."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    return np.array(((1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)),
                     (2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1)),
                     (2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2))))


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (phi, theta, psi) of a unit quaternion; theta in [-pi/2, pi/2]."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    s = 2 * (q0 * q2 - q1 * q3)
    return np.array((math.atan2(2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)),
                     math.asin(max(-1.0, min(1.0, s))),
                     math.atan2(2 * (q1 * q2 + q0 * q3), 1 - 2 * (q2 * q2 + q3 * q3))))


def quat_dot(q: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Quaternion kinematics q_dot = 1/2 q (x) [0, omega] for body rates omega."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    p, r_q, r = omega[0], omega[1], omega[2]
    return np.array((0.5 * (-q1 * p - q2 * r_q - q3 * r), 0.5 * (q0 * p - q3 * r_q + q2 * r),
                     0.5 * (q3 * p + q0 * r_q - q1 * r), 0.5 * (-q2 * p + q1 * r_q + q0 * r)))


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angle(s) to (-pi, pi]."""
    return np.arctan2(np.sin(a), np.cos(a))


def J_inv_dot(eta: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """Time derivative of J(eta)^-1 along eta_dot = J(eta) nu.

    d(J1^T)/dt = -S(omega) J1^T (eq 3.2 transposed); d(J2^-1)/dt by the chain rule in phi, theta.
    """
    eta2 = eta[3:6]
    cf, sf = math.cos(eta2[0]), math.sin(eta2[0])
    ct, st = math.cos(eta2[1]), math.sin(eta2[1])
    omega = nu[3:6]
    out = np.zeros((6, 6))
    out[:3, :3] = -S(omega) @ J1(eta2).T
    phid = omega[0] + sf * st / ct * omega[1] + cf * st / ct * omega[2]
    thd = cf * omega[1] - sf * omega[2]
    out[3, 5] = -ct * thd
    out[4, 4] = -sf * phid
    out[4, 5] = ct * cf * phid - st * sf * thd
    out[5, 4] = -cf * phid
    out[5, 5] = -ct * sf * phid - st * cf * thd
    return out
