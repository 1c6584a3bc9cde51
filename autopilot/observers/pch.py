"""PCH observer for INS + depth (section 6.6.1), run as a continuous-discrete observer.

Error e = x - x_hat. With the shaped error Hamiltonian (eq 6.26)
    H_se = 1/2 [e_nu^T M e_nu + e_eta1^T Lambda1 e_eta1 + e_eta2^T Lambda2 e_eta2],
    Lambda1 = diag(0, 0, lambda_z)   (x, y are not measured)
the observer is the model plus the injection
    eta1_hat' = J1 nu1_hat + D_o1 Lambda1 e_eta1
    eta2_hat' = J2 nu2_hat + D_o2 Lambda2 e_eta2
    M nu_hat' = tau - C nu_hat - D nu_hat - g + J1^T Lambda1 e_eta1 + J2^T Lambda2 e_eta2
                + (D_o3 - D_bar(nu_hat)) e_nu
so that, to first order, M e_nu' = -D_o3 e_nu - J^T Lambda e_eta and e_eta' = J e_nu - D_o Lambda e_eta,
and H_se' = -e_nu^T D_o3 e_nu - e_eta^T Lambda D_o Lambda e_eta <= 0.
Erratum: with e = x - x_hat the injection is the negative of eq 6.27 as printed (eqs 6.18 and
6.24 disagree on the sign of L y_tilde); R_o's third block is D_o3.

Continuous-discrete: samples arrive stamped with their measurement time; each channel's
innovation is formed when its sample arrives and held until the next one (or dropped when
the sample is older than ``max_age``). Between calls the observer integrates with forward
Euler sub-steps of at most ``h_max``. Horizontal position is the integral of J1 nu1_hat:
without position fixes it drifts (the thesis says so too).

Current and bias: the model has neither the ocean-current bias b of eq 2.16 nor the NED
current velocity of the plant (``plant_sim.current``), nor the INS biases. The INS velocity
injection absorbs a force bias with a steady velocity error D_o3 e_nu = J^T b (about b / 100
m/s in surge, b / 200 in sway: 0.01-0.04 m/s for the ch6 current), which the horizontal position
integrates; the current velocity only changes the drag (the INS velocity is over ground).

Inputs from a bus follow the rules of ``base`` (``counters()``): each channel holds its newest
sample by t_meas (an older one arriving later is ignored), a sample with a non-finite t_meas or
value is rejected, a call with time going back returns x_hat unchanged and keeps its samples for
the next call, a non-finite tau is replaced by the last finite one. Beacon fixes are not an
input of this observer: they are ignored and not counted.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from vehicle.dynamics import coriolis, damping
from vehicle.kinematics import J1, J2, wrap_angle
from vehicle.messages import DepthSample, InsSample, SensorSample
from vehicle.model import VehicleModel

from .base import Estimate, Ledger, all_finite


@dataclass(frozen=True)
class PCHObserverGains:
    lambda_z: float = 50.0                       # N/m            Lambda1 = diag(0, 0, lambda_z)
    Lambda2: tuple = (5.0, 50.0, 50.0)           # N m/rad
    D_o1: float = 0.02                           # m/(N s): depth correction rate D_o1 lambda_z [1/s]
    D_o2: tuple = (0.4, 0.04, 0.04)              # rad/(N m s): attitude rate D_o2 Lambda2 [1/s]
    D_o3: tuple = (100.0, 200.0, 200.0, 0.5, 30.0, 30.0)   # N s/m, N m s: velocity injection
    max_age: float = 0.5                         # s, innovations older than this are not used
    injection_sign: float = 1.0                  # +1: derived sign; -1: eq 6.27 as printed (diverges)
                                                 # (multiplies the injection on every evaluation)
    h_max: float = 0.02                          # s, integration sub-step (forward Euler)

    def __post_init__(self) -> None:
        if self.lambda_z < 0 or min(self.Lambda2) < 0 or self.D_o1 < 0 or min(self.D_o2) < 0:
            raise ValueError("observer gains must be >= 0")
        if min(self.D_o3) <= 0:
            raise ValueError("D_o3 must be positive definite")


class PCHObserver:
    def __init__(self, model: VehicleModel, gains: PCHObserverGains, eta0: np.ndarray,
                 nu0: np.ndarray | None = None, t0: float = 0.0) -> None:
        self.model = model
        self.k = gains
        self.eta = np.array(eta0, dtype=float)
        self.nu = np.zeros(6) if nu0 is None else np.array(nu0, dtype=float)
        self.t = float(t0)
        self._ins: InsSample | None = None
        self._depth: DepthSample | None = None
        self._ins_nu = np.zeros(6)                 # [velocity, omega] of self._ins
        self.Lambda2 = np.array(gains.Lambda2)
        self.D_o2 = np.array(gains.D_o2)
        self.D_o3 = np.diag(gains.D_o3)
        self._book = Ledger()
        # constants of _rhs, hoisted out of the tick (same operands, same rounding)
        self._D_o1_lambda_z = gains.D_o1 * gains.lambda_z        # depth correction rate, 1/s
        self._D_o2_Lambda2 = self.D_o2 * self.Lambda2            # attitude correction rates, 1/s
        self._M = np.ascontiguousarray(model.M, dtype=float)
        self._D_derivs = np.ascontiguousarray(model.params.D_derivs, dtype=float)

    @property
    def ins(self) -> InsSample | None:
        """The newest well-formed INS sample taken (by t_meas), or None."""
        return self._ins

    @property
    def n_rejected(self) -> int:
        """Malformed INS / depth samples (same as ``counters()["rejected_samples"]``)."""
        return self._book.n["rejected_samples"]

    def counters(self) -> dict[str, int]:
        return self._book.counters()

    def feed(self, samples) -> None:
        """Hold the newest well-formed INS and depth samples (by t_meas)."""
        book = self._book
        for s in book.admit(samples):
            if isinstance(s, InsSample):
                ok = all_finite(s.euler, s.velocity, s.omega)
            elif isinstance(s, DepthSample):
                ok = np.isfinite(s.depth)
            else:
                continue
            if not ok:
                book.n["rejected_samples"] += 1
            elif book.is_new(s):
                book.taken(s)
                if isinstance(s, InsSample):
                    self._ins = s
                    self._ins_nu = np.concatenate([s.velocity, s.omega])   # measured nu
                else:
                    self._depth = s

    def _rhs(self, eta: np.ndarray, nu: np.ndarray, tau: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Model (eqs 2.14-2.15) plus injection_sign x the injection of eq 6.27 (erratum sign).

        C(nu) and D(nu) are formed once and serve both the model and D_bar = C + D (eq 4.2);
        the products are the same numpy operations in the same order as the plain form
        (``m.C(nu) @ nu``, ..., ``R1.T @ [0, 0, lambda_z e_z]``), so the result is bit-identical."""
        m, k = self.model, self.k
        e2 = eta[3:6]
        R1, R2 = J1(e2), J2(e2)
        eta_dot = np.empty(6)
        eta_dot[:3] = R1 @ nu[:3]
        eta_dot[3:] = R2 @ nu[3:]
        C, D = coriolis(self._M, nu), damping(self._D_derivs, nu)
        force = tau - C @ nu - D @ nu - m.g(eta)
        ins, dep = self._ins, self._depth
        use_dep = dep is not None and t - dep.t_meas <= k.max_age
        use_ins = ins is not None and t - ins.t_meas <= k.max_age
        inj_eta, inj_force = np.zeros(6), np.zeros(6)
        if use_dep:
            e_z = dep.depth - eta[2]
            inj_eta[2] = self._D_o1_lambda_z * e_z
            inj_force[:3] = R1.T @ np.array([0.0, 0.0, k.lambda_z * e_z])
        if use_ins:
            e_a = wrap_angle(ins.euler - e2)
            inj_eta[3:] = self._D_o2_Lambda2 * e_a
            inj_force[3:] += R2.T @ (self.Lambda2 * e_a)
            e_nu = self._ins_nu - nu
            inj_force += (self.D_o3 - (C + D)) @ e_nu
        s = k.injection_sign
        if s == 1.0:                                        # 1.0 * x == x: skip the products
            return eta_dot + inj_eta, m.M_inv @ (force + inj_force)
        return eta_dot + s * inj_eta, m.M_inv @ (force + s * inj_force)

    def update(self, t: float, samples: Sequence[SensorSample], tau: np.ndarray) -> Estimate:
        """Take the new samples, integrate to time t with the applied tau held, return x_hat.
        With t earlier than self.t: x_hat unchanged, the samples are taken at the next call."""
        if self._book.going_back(t, self.t, samples):
            return Estimate(self.t, self.eta.copy(), self.nu.copy())
        tau = self._book.finite_tau(tau)
        self.feed(self._book.release(samples))
        while self.t < t - 1e-12:
            h = min(self.k.h_max, t - self.t)
            eta_dot, nu_dot = self._rhs(self.eta, self.nu, tau, self.t)
            self.eta = self.eta + h * eta_dot
            self.eta[3:] = wrap_angle(self.eta[3:])
            self.nu = self.nu + h * nu_dot
            self.t += h
        return Estimate(self.t, self.eta.copy(), self.nu.copy())
