"""Fused observer (beyond the thesis): the PCH observer for INS + depth between fixes, and
slow, late, lossy beacon fixes correcting its horizontal drift.

The PCH observer's horizontal position p_dr(t) is the integral of J1 nu1_hat and drifts
(velocity bias, current). The fused estimate is p(t) = p_dr(t) + dp(t), where the horizontal
correction (dp, dv) follows a constant-velocity drift model per axis, dp' = dv, dv' = noise,
estimated with a small Kalman filter at the fixes:
- latency: a fix is compared with p_dr at its own measurement time (interpolated from a short
  history) plus dp predicted to that time, and the result is predicted on to now. Because the
  correction states do not feed back into the vehicle dynamics, this equals re-predicting the
  whole observer from t_meas;
- outliers: a chi-square innovation gate (2 dof) rejects a fix, counted in ``rejected_fixes``;
- dropouts and slow rates need nothing special: the covariance grows between fixes;
- bus faults (``counters()``): a fix older than the correction state (out of order), a repeat
  of the last fix taken, or one with a non-finite t_meas or position is rejected; a call with
  time going back returns the last estimate unchanged (the blend factor
  a = (t - t_out) / blend_s would be negative) and keeps its samples for the next call; INS,
  depth and tau are screened by the PCH observer.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from vehicle.messages import BeaconFix, SensorSample

from .base import COUNTERS, Estimate, History, Ledger
from .pch import PCHObserver


@dataclass(frozen=True)
class FusedGains:
    drift_accel_psd: float = 1e-4      # (m/s)^2/s, random walk of the horizontal drift velocity
    pos_psd: float = 1e-3              # m^2/s, random walk of the position error itself
    gate_chi2: float = 13.8            # 2-dof chi-square gate (99.9 %)
    p0_pos: float = 25.0               # m^2, initial horizontal position variance
    p0_vel: float = 0.01               # (m/s)^2
    history_s: float = 20.0            # s of p_dr kept for latency compensation
    blend_s: float = 2.0               # s, a fix's correction is blended in over this time
                                       # (no step in the estimate the LOS guidance would turn on)


class FusedObserver:
    def __init__(self, pch: PCHObserver, gains: FusedGains = FusedGains()) -> None:
        self.pch = pch
        self.k = gains
        self.t_fix = pch.t                                  # time of the correction state
        self.x = np.zeros((2, 2))                           # per axis (x, y): [dp, dv]
        self.P = np.array([np.diag([gains.p0_pos, gains.p0_vel])] * 2)
        self._hist = History(pch.t, pch.eta[:2], gains.history_s)
        self.accepted_fixes = 0
        self._shown = np.zeros(2)                           # correction in the output, blended
        self.t = pch.t                                      # time of the last output
        self._book = Ledger()

    @property
    def n_rejected(self) -> int:
        return self.pch.n_rejected

    @property
    def rejected_fixes(self) -> int:
        return self._book.n["rejected_fixes"]

    def counters(self) -> dict[str, int]:
        """The PCH observer's counts (INS, depth, tau) plus this filter's (fixes, time)."""
        own, inner = self._book.counters(), self.pch.counters()
        out = {k: own.get(k, 0) + inner.get(k, 0) for k in COUNTERS}
        out["accepted_fixes"] = self.accepted_fixes
        return out

    def _estimate(self, t: float) -> Estimate:
        eta = self.pch.eta.copy()
        eta[:2] += self._shown
        return Estimate(t, eta, self.pch.nu.copy())

    def _predict(self, dt: float) -> None:
        F = np.array([[1.0, dt], [0.0, 1.0]])
        q, qp = self.k.drift_accel_psd, self.k.pos_psd
        Q = np.array([[qp * dt + q * dt ** 3 / 3, q * dt ** 2 / 2], [q * dt ** 2 / 2, q * dt]])
        for a in range(2):
            self.x[a] = F @ self.x[a]
            self.P[a] = F @ self.P[a] @ F.T + Q

    def _fix(self, f: BeaconFix) -> None:
        n = self._book.n
        p_dr = self._hist.at(f.t_meas)
        if p_dr is None or not np.all(np.isfinite(f.position)):
            n["rejected_fixes"] += 1            # too old for the history, or malformed
            return
        if f.t_meas < self.t_fix - 1e-9:
            n["rejected_fixes"] += 1            # older than the correction state
            n["out_of_order"] += 1
            return
        if not self._book.is_new(f):            # a repeat of the last fix taken
            n["rejected_fixes"] += 1
            return
        x_save, P_save = self.x.copy(), self.P.copy()
        self._predict(f.t_meas - self.t_fix)
        innov = f.position[:2] - (p_dr + self.x[:, 0])
        R = max(f.sigma, 1e-3) ** 2
        S = np.array([self.P[a][0, 0] + R for a in range(2)])
        if float(np.sum(innov ** 2 / S)) > self.k.gate_chi2:
            self.x, self.P = x_save, P_save     # reject: leave the filter as it was
            n["rejected_fixes"] += 1
            return
        for a in range(2):
            K = self.P[a][:, 0] / S[a]
            self.x[a] = self.x[a] + K * innov[a]
            self.P[a] = self.P[a] - np.outer(K, self.P[a][0, :])
        self.t_fix = f.t_meas
        self._book.taken(f)
        self.accepted_fixes += 1

    def update(self, t: float, samples: Sequence[SensorSample], tau: np.ndarray) -> Estimate:
        if self._book.going_back(t, self.t, samples):
            return self._estimate(self.t)
        samples = self._book.release(samples)
        fixes = self._book.admit(s for s in samples if isinstance(s, BeaconFix))
        est = self.pch.update(t, [s for s in samples if not isinstance(s, BeaconFix)], tau)
        self._hist.append(est.t, est.eta[:2])
        for f in fixes:
            self._fix(f)
        dt = t - self.t_fix
        target = self.x[:, 0] + self.x[:, 1] * dt            # correction predicted to now
        a = 1.0 if self.k.blend_s <= 0 else min(1.0, max(0.0, t - self.t) / self.k.blend_s)
        self._shown = self._shown + a * (target - self._shown)
        self.t = t
        eta = est.eta.copy()
        eta[:2] += self._shown
        return Estimate(t, eta, est.nu)
