"""Underactuated PCH tracking controller of chapter 5 with line-of-sight desired attitude.

Actuated body velocities (MARES: u, w, q, r; eq 5.3 orders them first with T) get the
shaped Hamiltonian (eqs 5.12-5.13)
    H_s = 1/2 nu^T M nu + 1/2 eta_t^T Q_hat eta_t,   Q_hat = diag(q_pos I3, q_ang I3)
and the matching condition (eqs 5.14-5.15) restricted to the range of G1:
    G1 u = [g - D_a nu - J^T Q_hat eta_t]_actuated rows
with the desired attitude (phi_d = phi, theta_d, psi_d from LOS, eqs 5.1-5.2).
Extra damping D_a acts only on actuated velocities (eq 5.19 with its sign slips corrected:
the shaped damping keeps the natural damping on the non-actuated rows; "AU" means "AN").
Erratum: eqs 5.16-5.18 and 5.22 write eta / eta_hat where the error eta_t is meant.
Sway and roll are never commanded: the annihilated rows are left to the natural dynamics.

The actuated set is configurable: ("surge", "heave", "pitch", "yaw") for MARES' 4 thrusters,
("surge", "pitch", "yaw") for the 3-DOF comparison of section 5.4.3 (heave then commanded 0).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.guidance.los import LineOfSight
from autopilot.guidance.trajectories import Reference
from vehicle.kinematics import J
from vehicle.model import VehicleModel
from vehicle.thrusters import ThrusterGeometry

from .base import ControlOutput
from .pch import angle_error

DOF = {"surge": 0, "sway": 1, "heave": 2, "roll": 3, "pitch": 4, "yaw": 5}


@dataclass(frozen=True)
class UnderactuatedGains:
    q_pos: float                       # eq 5.13
    q_ang: float                       # eq 5.13 (thesis: > 10 q_pos)
    D_a: np.ndarray                    # (6,) extra damping; only actuated entries may be > 0
    actuated: tuple[str, ...] = ("surge", "heave", "pitch", "yaw")
    los_look_ahead: float = 3.0        # m, LOS guard (see guidance.los); 0 = eq 5.1 as printed
    los_min_distance: float = 0.5      # m

    def __post_init__(self) -> None:
        if not (self.q_pos > 0 and self.q_ang > 0):
            raise ValueError("q_pos and q_ang must be > 0")
        bad = [d for d in self.actuated if d not in DOF]
        if bad:
            raise ValueError(f"unknown actuated axes {bad}; use {list(DOF)}")
        idx = [DOF[d] for d in self.actuated]
        off = [i for i in range(6) if i not in idx and self.D_a[i] != 0]
        if off:
            raise ValueError("D_a must be zero on non-actuated axes (eq 5.19)")
        if np.any(self.D_a < 0):
            raise ValueError("D_a must be >= 0")


class Allocator:
    """Thruster forces for a generalised force on the actuated axes, saturation-aware.

    Rows the thrusters reach but the controller does not actuate (heave in the 3-DOF case)
    are commanded to zero; least squares (pseudo-inverse) over the reachable rows. Attitude
    moments have priority: when the request does not fit in the thruster limits, the
    translational part (surge, heave) is scaled down by the largest factor s in [0, 1] that
    fits, so a large position error cannot use up the tail thrusters' differential (yaw).
    """

    def __init__(self, thrusters: ThrusterGeometry, actuated_idx: list[int],
                 priority: bool = True) -> None:
        B = thrusters.B_T
        self.rows = [i for i in range(6) if np.any(np.abs(B[i]) > 1e-12)]
        missing = [i for i in actuated_idx if i not in self.rows]
        if missing:
            raise ValueError(f"thrusters cannot act on axes {missing}")
        self.actuated = list(actuated_idx)
        self.pinv = np.linalg.pinv(B[self.rows])
        self.f_min, self.f_max = thrusters.f_min, thrusters.f_max
        self.priority = priority
        self._lo = np.array([1.0 if (i in self.actuated and i < 3) else 0.0 for i in self.rows])
        self._hi = np.array([1.0 if (i in self.actuated and i >= 3) else 0.0 for i in self.rows])

    def __call__(self, tau: np.ndarray) -> np.ndarray:
        want = tau[self.rows]
        if not self.priority:
            return self.pinv @ (want * (self._lo + self._hi))
        f_hi = self.pinv @ (want * self._hi)
        f_lo = self.pinv @ (want * self._lo)
        f = f_hi + f_lo
        if np.all(f <= self.f_max) and np.all(f >= self.f_min):
            return f
        s = 1.0                                  # largest s with f_min <= f_hi + s f_lo <= f_max
        for a, b in zip(f_hi, f_lo):
            if b > 1e-12:
                s = min(s, (self.f_max - a) / b)
            elif b < -1e-12:
                s = min(s, (self.f_min - a) / b)
        return f_hi + max(0.0, s) * f_lo


class UnderactuatedPCH:
    def __init__(self, model: VehicleModel, gains: UnderactuatedGains) -> None:
        self.model = model
        self.k = gains
        self.idx = [DOF[d] for d in gains.actuated]
        self.Q_hat = np.diag([gains.q_pos] * 3 + [gains.q_ang] * 3)
        self.D_a = np.diag(gains.D_a)
        self.los = LineOfSight(gains.los_look_ahead, gains.los_min_distance)
        self.allocate = Allocator(model.params.thrusters, self.idx)
        self._mask = np.zeros(6)
        self._mask[self.idx] = 1.0

    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, ref: Reference,
             dt: float) -> ControlOutput:
        m = self.model
        theta_d, psi_d = self.los(eta[:3], ref.eta[:3], ref.eta_dot[:3], eta[5])
        eta_d = np.array([*ref.eta[:3], eta[3], theta_d, psi_d])        # phi_d = phi
        eta_t = angle_error(eta, eta_d)
        tau_full = m.g(eta) - self.D_a @ nu - J(eta).T @ (self.Q_hat @ eta_t)   # eq 5.15
        tau = tau_full * self._mask                                      # G1-perp rows dropped
        f = self.allocate(tau)
        H_s = 0.5 * float(nu @ m.M @ nu) + 0.5 * float(eta_t @ self.Q_hat @ eta_t)
        return ControlOutput(tau=m.params.thrusters.B_T @ f, thrust=f, H_s=H_s, eta_d=eta_d,
                             extra={"los_guarded": self.los.n_guarded})
