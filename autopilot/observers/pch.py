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
Euler sub-steps of at most ``h_max`` (a compiled kernel, ``predict.pch_advance``: C(nu) and
D(nu) never formed).
Horizontal position is the integral of J1 nu1_hat:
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

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from auv.vehicle.messages import DepthSample, InsSample, SensorSample
from auv.vehicle.model import VehicleModel

from .base import Estimate, Ledger
from .predict import NO_SAMPLE, pch_advance, pch_constants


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
    """The observer of the module doc. The state x_hat = [eta_hat, nu_hat] is one float64
    array of 12 that the compiled ``_advance`` moves on in place; ``eta`` and ``nu`` read (a
    copy) and set it. The held innovations' sources (newest INS and depth sample) are kept as
    float64 arrays, t_meas = -inf while there is none."""

    def __init__(self, model: VehicleModel, gains: PCHObserverGains, eta0: np.ndarray,
                 nu0: np.ndarray | None = None, t0: float = 0.0) -> None:
        self.model = model
        self.k = gains
        self._x = np.zeros(12)
        self.eta = eta0
        self.nu = np.zeros(6) if nu0 is None else nu0
        self.t = float(t0)
        self._ins: InsSample | None = None
        self._depth: DepthSample | None = None
        # t_meas, euler (3), velocity (3), omega (3), position_dr (2), 1 if position_dr is finite
        self._ins_m = np.array([NO_SAMPLE] + [0.0] * 12)
        self._dep_m = np.array([NO_SAMPLE, 0.0])          # t_meas, depth
        self.Lambda2 = np.array(gains.Lambda2)
        self.D_o2 = np.array(gains.D_o2)
        self.D_o3 = np.diag(gains.D_o3)
        self._book = Ledger()
        self._c = pch_constants(model, gains.lambda_z, gains.D_o1, gains.max_age, gains.injection_sign,
                                gains.h_max, gains.Lambda2, gains.D_o2, gains.D_o3)

    @property
    def eta(self) -> np.ndarray:
        """eta_hat (a copy)."""
        return self._x[:6].copy()

    @eta.setter
    def eta(self, value: np.ndarray) -> None:
        self._x[:6] = np.asarray(value, dtype=float).reshape(6)

    @property
    def nu(self) -> np.ndarray:
        """nu_hat (a copy)."""
        return self._x[6:].copy()

    @nu.setter
    def nu(self, value: np.ndarray) -> None:
        self._x[6:] = np.asarray(value, dtype=float).reshape(6)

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
        isfinite = math.isfinite
        for s in book.admit(samples):
            if isinstance(s, InsSample):                   # measured nu = [velocity, omega]
                m = (*s.euler.ravel().tolist(), *s.velocity.ravel().tolist(), *s.omega.ravel().tolist())
                if len(m) != 9 or not all(map(isfinite, m)):
                    book.n["rejected_samples"] += 1
                elif book.take_new(s):
                    self._ins = s
                    dr = s.position_dr.ravel().tolist()          # for the fused observer's dead reckoning
                    dr_ok = len(dr) == 3 and all(map(isfinite, dr))
                    self._ins_m = np.array((s.t_meas, *m, *(dr[:2] if dr_ok else (0.0, 0.0)), dr_ok), dtype=float)
            elif isinstance(s, DepthSample):
                if not isfinite(s.depth):
                    book.n["rejected_samples"] += 1
                elif book.take_new(s):
                    self._depth = s
                    self._dep_m = np.array((s.t_meas, s.depth), dtype=float)

    def _advance(self, t_end: float, tau: Sequence[float]) -> None:
        """Forward-Euler sub-steps of at most h_max from self.t to t_end of the model (eqs
        2.14-2.15) plus injection_sign x the injection of eq 6.27 (erratum sign):
            eta_hat' = J(eta_hat) nu_hat + D_o Lambda e_eta
            M nu_hat' = tau - C nu_hat - D nu_hat - g + J1^T Lambda1 e_eta1 + J2^T Lambda2 e_eta2
                        + (D_o3 - C - D) e_nu
        with each innovation used while its sample is at most max_age old: one call of the
        compiled kernel ``predict.pch_advance`` (C(nu) and D(nu) never formed)."""
        tau = tau if type(tau) is np.ndarray else np.array(tau, dtype=float)
        self.t = float(pch_advance(self._x, self.t, float(t_end), tau, self._c, self._dep_m, self._ins_m))

    def _take(self, t: float, samples: Sequence[SensorSample], tau: np.ndarray) -> np.ndarray | None:
        """Take the samples and screen tau (``update`` up to its prediction): the tau to apply,
        or None (samples deferred) if t is earlier than self.t."""
        book = self._book
        if book.going_back(t, self.t, samples):
            return None
        tau = book.finite_tau(tau)
        self.feed(book.release(samples))
        return tau

    def _step(self, t: float, samples: Sequence[SensorSample], tau: np.ndarray) -> bool:
        """Take the samples and integrate to t (``update`` without the Estimate); False (x_hat
        unchanged, samples deferred) if t is earlier than self.t."""
        tau = self._take(t, samples, tau)
        if tau is None:
            return False
        if self.t < t - 1e-12:
            self._advance(float(t), tau)
        return True

    def update(self, t: float, samples: Sequence[SensorSample], tau: np.ndarray) -> Estimate:
        """Take the new samples, integrate to time t with the applied tau held, return x_hat.
        With t earlier than self.t: x_hat unchanged, the samples are taken at the next call."""
        self._step(t, samples, tau)
        x = self._x.copy()                                 # one array; eta, nu are views of it
        return Estimate(self.t, x[:6], x[6:])
