"""Fully actuated PCH controllers of chapter 4: stage 1 (eq 4.44), stage 2 L2 term
(Theorem 4.2, eqs 4.15/4.69) and stage 3 adaptive L2 (Theorem 4.3, eq 4.73).

Stage 1, literal (section 4.6.1), x_d = [eta_d, 0]:
    phi_1 = g(eta) - J^T Q_hat eta_t - D_a nu                                    (eq 4.44)
    H_s   = 1/2 nu^T M nu + 1/2 eta_t^T Q_hat eta_t                             (eq 4.41)
Erratum: eq 4.44 line 2 prints ``J^T Q_hat eta``; the error eta_t = eta - eta_d is meant.
With a moving eta_d this is a moving set-point regulator and lags.

Stage 1, tracking (beyond the thesis, documented): error coordinates nu_t = nu - nu_r,
nu_r = J^-1 eta_d_dot, and H_s = 1/2 nu_t^T M nu_t + 1/2 eta_t^T Q_hat eta_t:
    phi_1 = M nu_r_dot + C(nu) nu_r + D(nu) nu_r + g - J^T Q_hat eta_t - D_a nu_t
gives M nu_t_dot = -(C + D + D_a) nu_t - J^T Q_hat eta_t, eta_t_dot = J nu_t, so
H_s_dot = -nu_t^T (D + D_a) nu_t on a moving path too.

Stage 2: phi_2 = -1/2 [1/gamma^2 I + h^T h] nu_e with h = nu_e^T Q_hat (eq 4.69), nu_e = nu
(literal) or nu_t (tracking). Erratum: eq 4.70 prints a + sign; only the - sign of eq 4.15
makes H_s a storage function (``l2_sign`` selects, for the test that shows it).

Stage 3: drag uncertainty Delta D = diag(eps) |nu| on the diagonal. The matching condition
(eq 4.71) is Phi^T theta = -Delta D nu, so Phi^T = -diag(|nu_i| nu_i) ("corrected"); eq 4.73
prints -diag(|nu_i|) ("thesis"), which does not match a quadratic-drag error. Both available.
phi_3 = -Phi^T theta_hat, theta_hat' = (G1 Phi^T Q)^T grad_Hs = Q Phi nu_e, integrated with
forward Euler at the controller rate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.guidance.trajectories import Reference
from auv.vehicle.kinematics import wrap_angle
from auv.jit import as_kernel_array
from auv.vehicle.model import VehicleModel

from . import pch_kernel
from .base import ControlOutput

FORMS = ("literal", "tracking")
PHI_FORMS = ("corrected", "thesis")


@dataclass(frozen=True)
class PCHGains:
    Q_hat: np.ndarray                  # (6,) diagonal of Q_hat (eq 4.41)
    D_a: np.ndarray                    # (6,) diagonal of D_a (eq 4.42), >= 0
    form: str = "literal"              # literal | tracking
    gamma: float | None = None         # stage 2 when set
    l2_sign: float = -1.0              # -1: eq 4.15 (correct); +1: eq 4.70 as printed
    adaptive_Q: np.ndarray | None = None   # (6,) stage 3 estimator gain when set
    phi_form: str = "corrected"
    theta0: np.ndarray | None = None

    def __post_init__(self) -> None:
        if np.any(self.Q_hat <= 0):
            raise ValueError("Q_hat must be positive definite (condition C2)")
        if np.any(self.D_a < 0):
            raise ValueError("D_a must be positive semi-definite (condition C1)")
        if self.form not in FORMS:
            raise ValueError(f"form must be one of {FORMS}")
        if self.gamma is not None and not self.gamma > 0:
            raise ValueError("gamma must be > 0")
        if self.phi_form not in PHI_FORMS:
            raise ValueError(f"phi_form must be one of {PHI_FORMS}")


def angle_error(eta: np.ndarray, eta_d: np.ndarray) -> np.ndarray:
    """eta_t = eta - eta_d with the three angle errors wrapped to (-pi, pi]."""
    e = eta - eta_d
    e[3:] = wrap_angle(e[3:])
    return e


class PCHController:
    """Stages 1-3 of chapter 4 on the nominal model (fully actuated: outputs tau)."""

    G1 = np.vstack([np.zeros((6, 6)), np.eye(6)])   # eq 4.4
    actuated = None                                  # fully actuated: least-squares allocation

    def __init__(self, model: VehicleModel, gains: PCHGains) -> None:
        self.model = model
        self.k = gains
        self.Q_hat = np.diag(gains.Q_hat)
        self.D_a = np.diag(gains.D_a)
        self.theta_hat = (np.zeros(6) if gains.theta0 is None else np.array(gains.theta0, dtype=float))
        self._adaptive = gains.adaptive_Q is not None
        self._c = pch_kernel.constants(gains.Q_hat, gains.D_a, float(model.WB), model.rW,
                                       gains.form == "tracking", gains.gamma, float(gains.l2_sign),
                                       gains.adaptive_Q, gains.phi_form == "corrected", model.M,
                                       model.params.D_derivs)

    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, ref: Reference,
             dt: float) -> ControlOutput:
        """One step: one call of the compiled ``pch_kernel.pch_step`` (the equations of the
        module docstring)."""
        f64 = as_kernel_array
        o = np.empty(7)
        th = self.theta_hat.copy() if self._adaptive else self.theta_hat
        pch_kernel.pch_step(f64(eta), f64(nu), f64(ref.eta),
                            f64(ref.eta_dot), f64(ref.eta_ddot), th, float(dt),
                            self._c, o)
        extra = {}
        if self._adaptive:
            self.theta_hat = th
            extra["theta_hat"] = th.copy()
        return ControlOutput(tau=o[:6], H_s=float(o[6]), eta_d=ref.eta, extra=extra)

    def applied(self, tau: np.ndarray) -> None:
        """The law keeps no memory of the applied force."""
