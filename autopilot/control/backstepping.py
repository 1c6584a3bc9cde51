"""Backstepping baseline of section 3.4 (Aguiar and Pascoal), position tracking for an
underactuated vehicle with thrust u1 and rotational virtual controls, eqs 3.5-3.23.

    e   = J1^T (eta1 - eta1_d)                                            (eq 3.5)
    z1  = nu1 - J1^T eta1_d_dot + k_e M1^-1 e                             (eq 3.9)
    M1 z1_dot = S(M1 z1) nu2 + Gamma nu2 + g1 u1 + h                      (eq 3.11, corrected)
    Gamma = S(M1 J1^T eta1_d_dot) - M1 S(J1^T eta1_d_dot)
    h = f1 - M1 J1^T eta1_d_ddot + k_e z1 - k_e^2 M1^-1 e
    phi = z1 - delta,  B = [g1, S(M1 delta) + Gamma]                      (eq 3.14)
    alpha = B^-1 [-h - M1^-1 e - M1^-1 K_phi phi]                         (eq 3.16)
    u1 = alpha_1,  z2 = nu2 - alpha_{2..}                                 (eqs 3.17-3.18)
    beta = [rhs of the rotational dynamics] - M2 [0 I] alpha_dot + (Gamma^T - S(M1 delta)) M1 phi
    u2 = -G2^-1 (beta + K_z2 z2)                                          (eq 3.22, corrected)

Errata handled: eq 3.11 misses the factor nu2 on S(M1 z1) and Gamma; the cross term of
eq 3.19 is +phi^T M1 [S(M1 delta) + Gamma] z2 (no "+ -"); eq 3.21 has -M2 [0 I3] alpha_dot.

MARES has no roll torque, so the rotational virtual control is (q, r) only: alpha in R^3 =
(u1, q_d, r_d); the roll column of S(M1 delta) + Gamma multiplies the measured p and goes
into h. f1 (and the rotational right-hand side) come from the nominal model (drag, Coriolis
beyond the S(nu2) M1 nu1 term, restoring); the off-diagonal inertia M12 is neglected, as
the design assumes.

alpha_dot: alpha depends on (eta, nu, t) through eta_d..eta_d_ddot, so alpha_dot needs the
third derivative of the reference (C^3). It is computed as a central difference of alpha
along the model's own vector field: (alpha(x + eps x_dot, t + eps) - alpha(x - eps x_dot,
t - eps)) / 2 eps, with x_dot = (J nu, M^-1 (tau_prev + rhs)) and the reference moved to
t +- eps by its Taylor series (eta_d, its first three derivatives), so the difference of the
reference acceleration is exactly eta_d_dddot. No measured accelerations are differentiated.
"""
from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from autopilot.guidance.trajectories import Reference
from numba import njit

from vehicle.dynamics import coriolis_times_nu, damping_times_nu, matvec, restoring
from vehicle.kinematics import J, J1, S
from vehicle.model import VehicleModel

from .base import ControlOutput
from .underactuated import DOF


@njit(cache=True)
def _alpha_kernel(eta, nu, p_d, v_d_ned, a_d_ned, M, D_derivs, WB, rW, M1, M1_inv, k_e, K_phi, delta):
    """alpha of eq 3.16 (with phi and S(M1 delta) + Gamma); compiled: it runs 3 times a step."""
    R = J1(eta[3:6])
    nu1 = nu[:3].copy()
    nu2 = nu[3:].copy()
    e = matvec(R.T, eta[:3] - p_d)                                      # eq 3.5
    v_d = matvec(R.T, v_d_ned)
    z1 = nu1 - v_d + k_e * matvec(M1_inv, e)                            # eq 3.9
    phi = z1 - delta
    Gamma = S(matvec(M1, v_d)) - M1 @ S(v_d)
    B_nu = S(matvec(M1, delta)) + Gamma
    r3 = np.ascontiguousarray(R[2])
    rhs_lin = -(coriolis_times_nu(M, nu) + damping_times_nu(D_derivs, nu) + restoring(WB, rW, r3))[:3]
    f1 = rhs_lin + matvec(S(nu2), matvec(M1, nu1))
    h = (f1 - matvec(M1, matvec(R.T, a_d_ned)) + k_e * z1 - k_e * k_e * matvec(M1_inv, e)
         + B_nu[:, 0] * nu2[0])                                          # measured roll rate
    B = np.empty((3, 3))
    B[:, 0] = np.array([1.0, 0.0, 0.0])
    B[:, 1] = B_nu[:, 1]
    B[:, 2] = B_nu[:, 2]
    alpha = np.linalg.solve(B, -h - matvec(M1_inv, e) - matvec(M1_inv, K_phi * phi))   # eq 3.16
    return alpha, phi, B_nu, e


@dataclass(frozen=True)
class BacksteppingGains:
    k_e: float
    K_phi: np.ndarray          # (3,) diagonal
    K_z2: np.ndarray           # (2,) diagonal (pitch, yaw rate errors)
    delta: np.ndarray          # (3,) design vector making B full rank
    fd_eps: float = 1e-3       # s, central-difference step for alpha_dot

    def __post_init__(self) -> None:
        if not self.k_e > 0 or np.any(self.K_phi <= 0) or np.any(self.K_z2 <= 0):
            raise ValueError("backstepping gains must be positive")


def _shift(ref: Reference, h: float) -> Reference:
    """The reference at t + h from its derivatives at t (third-order Taylor series)."""
    p, v, a, j = ref.eta, ref.eta_dot, ref.eta_ddot, ref.eta_dddot
    return Reference(p + h * v + h * h / 2 * a + h ** 3 / 6 * j, v + h * a + h * h / 2 * j,
                     a + h * j, j)


class Backstepping:
    def __init__(self, model: VehicleModel, gains: BacksteppingGains) -> None:
        self.model = model
        self.k = gains
        M = model.M
        self.M1 = M[:3, :3].copy()
        self.M1_inv = np.linalg.inv(self.M1)
        self.M1_sq = self.M1 @ self.M1
        self.M2qr = M[4:6, 4:6].copy()
        self.actuated = (DOF["surge"], DOF["pitch"], DOF["yaw"])
        self.tau_prev = np.zeros(6)

    def reset(self) -> None:
        self.tau_prev = np.zeros(6)

    def _rhs(self, eta: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """Nominal M nu_dot without the control: -(C nu + D nu + g)."""
        m = self.model
        return -(m.C(nu) @ nu + m.D(nu) @ nu + m.g(eta))

    def _alpha(self, eta: np.ndarray, nu: np.ndarray, ref: Reference):
        k, m = self.k, self.model
        return _alpha_kernel(np.ascontiguousarray(eta, dtype=float), np.ascontiguousarray(nu, dtype=float),
                             np.ascontiguousarray(ref.eta[:3]), np.ascontiguousarray(ref.eta_dot[:3]),
                             np.ascontiguousarray(ref.eta_ddot[:3]), m.M, m.params.D_derivs, m.WB, m.rW,
                             self.M1, self.M1_inv, k.k_e, np.asarray(k.K_phi, dtype=float),
                             np.asarray(k.delta, dtype=float))

    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, ref: Reference,
             dt: float) -> ControlOutput:
        k, m = self.k, self.model
        alpha, phi, B_nu, e = self._alpha(eta, nu, ref)
        z2 = nu[4:6] - alpha[1:]                                        # eq 3.18
        rhs = self._rhs(eta, nu)
        eta_dot = J(eta) @ nu
        nu_dot = m.M_inv @ (self.tau_prev + rhs)
        eps = k.fd_eps
        a_p = self._alpha(eta + eps * eta_dot, nu + eps * nu_dot, _shift(ref, eps))[0]
        a_m = self._alpha(eta - eps * eta_dot, nu - eps * nu_dot, _shift(ref, -eps))[0]
        alpha_dot = (a_p - a_m) / (2 * eps)
        beta = rhs[4:6] - self.M2qr @ alpha_dot[1:] + B_nu[:, 1:].T @ (self.M1 @ phi)
        u2 = -(beta + k.K_z2 * z2)                                     # eq 3.22, G2 = I
        tau = np.array([alpha[0], 0.0, 0.0, 0.0, u2[0], u2[1]])
        V3 = (0.5 * float(e @ e) + 0.5 * float(phi @ self.M1_sq @ phi)
              + 0.5 * float(z2 @ self.M2qr @ z2))
        return ControlOutput(tau=tau, H_s=V3, eta_d=ref.eta, extra={"alpha": alpha})

    def applied(self, tau: np.ndarray) -> None:
        """The force the thrusters can actually apply, B_T sat(f) (used in alpha_dot)."""
        self.tau_prev = np.array(tau, dtype=float)

