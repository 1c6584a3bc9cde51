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
from auv.vehicle.model import VehicleModel

from .base import ControlOutput
from .underactuated import DOF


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
        from . import _kernels                 # here: numba costs ~0.35 s of a start that flies another law
        self._alpha_out, self._kernel = _kernels.alpha_out, _kernels.backstepping_step
        self._c = _kernels.pack(M, model.M_inv, model.params.D_derivs, self.M1, self.M1_inv, self.M2qr, self.M1_sq,
                       model.WB, model.rW, gains.k_e, gains.K_phi, gains.K_z2, gains.delta, float(gains.fd_eps))

    def reset(self) -> None:
        self.tau_prev = np.zeros(6)

    def _rhs(self, eta: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """Nominal M nu_dot without the control: -(C nu + D nu + g)."""
        m = self.model
        return -(m.C(nu) @ nu + m.D(nu) @ nu + m.g(eta))

    def _alpha(self, eta: np.ndarray, nu: np.ndarray, ref: Reference):
        """(alpha, phi, S(M1 delta) + Gamma, e) of eq 3.16 at this state (the step's kernel)."""
        o = np.empty(18)
        self._alpha_out(np.concatenate((eta, nu, ref.eta[:3], ref.eta_dot[:3], ref.eta_ddot[:3]), dtype=float), self._c, o)
        return o[0:3], o[3:6], o[6:15].reshape(3, 3), o[15:18]

    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, ref: Reference,
             dt: float) -> ControlOutput:
        """eqs 3.5-3.22 in one compiled call (``_kernels.backstepping_step``)."""
        s = np.concatenate((eta, nu, ref.eta[:3], ref.eta_dot[:3], ref.eta_ddot[:3], ref.eta_dddot[:3],
                            self.tau_prev), dtype=float)
        out = np.empty(10)
        self._kernel(s, self._c, out)
        return ControlOutput(tau=out[:6], H_s=float(out[6]), eta_d=ref.eta, extra={"alpha": out[7:]})

    def applied(self, tau: np.ndarray) -> None:
        """The force the thrusters can actually apply, B_T sat(f) (used in alpha_dot)."""
        self.tau_prev = np.array(tau, dtype=float)

