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
The LOS desired attitude comes from the guidance stage (``guidance.LOSGuidance``) and the
thruster forces from the allocation stage (``autopilot.allocation``).

The actuated set is configurable: ("surge", "heave", "pitch", "yaw") for MARES' 4 thrusters,
("surge", "pitch", "yaw") for the 3-DOF comparison of section 5.4.3 (heave then commanded 0).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from autopilot.guidance.trajectories import Reference
from auv.jit import as_kernel_array
from auv.vehicle.model import VehicleModel

from . import underactuated_kernel
from .base import ControlOutput

DOF = {"surge": 0, "sway": 1, "heave": 2, "roll": 3, "pitch": 4, "yaw": 5}


@dataclass(frozen=True)
class UnderactuatedGains:
    q_pos: float                       # eq 5.13
    q_ang: float                       # eq 5.13 (thesis: > 10 q_pos)
    D_a: np.ndarray                    # (6,) extra damping; only actuated entries may be > 0
    actuated: tuple[str, ...] = ("surge", "heave", "pitch", "yaw")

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


class UnderactuatedPCH:
    def __init__(self, model: VehicleModel, gains: UnderactuatedGains) -> None:
        self.model = model
        self.k = gains
        self.idx = [DOF[d] for d in gains.actuated]
        self.Q_hat = np.diag([gains.q_pos] * 3 + [gains.q_ang] * 3)
        self.D_a = np.diag(gains.D_a)
        self.actuated = tuple(self.idx)
        self._mask = np.zeros(6)
        self._mask[self.idx] = 1.0
        self._set_constants()

    def _set_constants(self) -> None:
        m = self.model
        self._c = underactuated_kernel.thesis_constants(float(self.k.q_pos), float(self.k.q_ang), float(m.WB),
                                                        m.rW, self.k.D_a, self._mask, m.M)

    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, ref: Reference,
             dt: float) -> ControlOutput:
        """``ref.eta`` is the desired pose with the LOS attitude (guidance.LOSGuidance). One call
        of the compiled ``underactuated_kernel.thesis_step``."""
        o = np.empty(7)
        f64 = as_kernel_array
        underactuated_kernel.thesis_step(f64(eta), f64(nu),
                                         f64(ref.eta), self._c, o)
        return ControlOutput(tau=o[:6], H_s=float(o[6]), eta_d=ref.eta)

    def set_stiffness(self, q_pos: float, q_ang: float) -> None:
        """New q_pos, q_ang of eq 5.13 from the next step (MAVLink UPCH_Q_POS / UPCH_Q_ANG)."""
        self.k = replace(self.k, q_pos=float(q_pos), q_ang=float(q_ang))
        self.Q_hat = np.diag([self.k.q_pos] * 3 + [self.k.q_ang] * 3)
        self._set_constants()

    def applied(self, tau: np.ndarray) -> None:
        """The law keeps no memory of the applied force."""
