"""Fused observer (beyond the thesis): the PCH observer for INS + depth between fixes, and
slow, late, lossy beacon fixes correcting a dead-reckoned horizontal position.

GNSS fixes (``GnssFix``, at the surface only) are horizontal position fixes too: they go
through the same update and gate as a beacon fix, with their own sigma. They count in
``accepted_fixes`` / ``rejected_fixes`` and also in ``gnss_accepted`` / ``gnss_rejected``.
A fix older than the correction state is rejected whichever channel it is on (a slow beacon
fix measured before a GNSS fix already taken is lost; with both at 1 Hz on the same instants,
as in ``configs/sensors/field.yaml``, none is while the beacon's latency stays under 1.1 s,
i.e. within about 900 m of it).

Dead reckoning p_dr(t) (``dead_reckoning``):
- "ins" (default): the INS's own dead-reckoned position (``InsSample.position_dr``, the integral
  of J1(measured attitude) x measured body velocity, over ground), used as increments from the
  observer's launch pose; between INS samples (and before the first) it moves with the PCH
  observer's velocity. Its error is the INS velocity bias and heading bias times the speed:
  nearly constant in the body frame (T = 600 s) and blind to the ocean current;
- "model": the PCH observer's horizontal position, the integral of J1 nu1_hat; its velocity
  error includes the unmodelled current force (D_o3 e_nu = b: 0.01-0.04 m/s, T = 60 s).
The fused estimate is p(t) = p_dr(t) + dp(t), where the correction (dp, d) follows a drift
model dp' = G(t) d, d' = noise, estimated with a small Kalman filter (4 states) at the fixes:
- ``drift_frame`` "body" (default): d is a body-frame (surge, sway) drift velocity and
  G = R(psi_hat), the horizontal rotation by the estimated heading; over an interval the
  filter uses the exact integral of R(psi_hat) from a history (the drift of a circle turns
  with the vehicle); "ned": d is a NED drift velocity, G = I (the constant-velocity model);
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
  depth and tau are screened by the PCH observer (an INS sample with a non-finite
  ``position_dr`` is not used for dead reckoning).

Current and bias: the PCH observer's model has neither the current force b of eq 2.16 nor the
NED current velocity (``plant_sim.current``); with "ins" dead reckoning neither reaches the
horizontal estimate (the INS velocity is over ground), with "model" the force b does (see
``pch``). The INS biases are not states: the drift velocity d absorbs their effect on p.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from auv.vehicle.messages import PositionFix, SensorSample

from .base import COUNTERS, FIX_TYPES, Estimate, History, Ledger, all_finite, take_fix
from .pch import PCHObserver
from .predict import (ADVANCE, BLEND, F_DR, F_GAMMA, F_GAMMA_FIX, F_PDR, F_SHOWN, F_T, F_X, N_FUSED, NO_SAMPLE,
                      fused_tick)

DEAD_RECKONING = ("ins", "model")
GNSS_COUNTERS = ("gnss_accepted", "gnss_rejected")
DRIFT_FRAMES = ("body", "ned")


@dataclass(frozen=True)
class FusedGains:
    # from the INS spec (configs/sensors): d changes with the velocity bias, 2 sigma^2 / T =
    # 2 (0.005)^2 / 600 = 8e-8, and the heading bias x speed, 2 (0.002 x 1 m/s)^2 / 600 = 1e-8;
    # p_dr's own random walk is the velocity white noise x the INS period, 0.01^2 x 0.02 = 2e-6
    drift_accel_psd: float = 1e-7      # (m/s)^2/s, random walk of the drift velocity d
    pos_psd: float = 2e-6              # m^2/s, random walk of the position error itself
    gate_chi2: float = 13.8            # 2-dof chi-square gate (99.9 %)
    p0_pos: float = 25.0               # m^2, initial horizontal position variance
    p0_vel: float = 0.01               # (m/s)^2
    history_s: float = 20.0            # s of p_dr kept for latency compensation
    blend_s: float = 2.0               # s, a fix's correction is blended in over this time
                                       # (no step in the estimate the LOS guidance would turn on;
                                       # only the steps are blended, the drift is not delayed)
    dead_reckoning: str = "ins"        # "ins" (INS position_dr increments) | "model" (PCH position)
    drift_frame: str = "body"          # "body" (d in surge/sway, rotated by psi_hat) | "ned"

    def __post_init__(self) -> None:
        if self.dead_reckoning not in DEAD_RECKONING:
            raise ValueError(f"dead_reckoning must be one of {DEAD_RECKONING}, got {self.dead_reckoning!r}")
        if self.drift_frame not in DRIFT_FRAMES:
            raise ValueError(f"drift_frame must be one of {DRIFT_FRAMES}, got {self.drift_frame!r}")


class FusedObserver:
    """See the module doc. The per-tick work (the PCH prediction, dead reckoning, the correction
    predicted to now, the blend) is one call of the compiled ``predict.fused_tick``; the Kalman
    filter (x, P: numpy) runs at the fixes only."""

    def __init__(self, pch: PCHObserver, gains: FusedGains = FusedGains()) -> None:
        self.pch = pch
        self.k = gains
        self.t_fix = pch.t                                  # time of the correction state
        self.P = np.diag([gains.p0_pos] * 2 + [gains.p0_vel] * 2)
        # the per-tick state, moved on by the compiled predict.fused_tick (layout: predict.F_*):
        # self.t, p_dr, Gamma (integral of G(t) dt, 2 x 2 flat), Gamma at t_fix, the filter's
        # x = [dp_N, dp_E, d_1, d_2], the correction shown, the fix steps not yet shown, ...
        self._f = np.zeros(N_FUSED)
        self._f[F_T] = pch.t                                # time of the last output
        self._f[F_PDR:F_PDR + 2] = pch._x[:2]               # dead-reckoned position at self.t
        # history of [p_dr (2), Gamma (4)] for latency compensation
        self._hist = History(pch.t, self._f[F_PDR:F_GAMMA + 4], gains.history_s)
        self._f[F_DR] = NO_SAMPLE                           # no INS sample used for dead reckoning yet
        self._cf = np.array([gains.drift_frame == "body", gains.dead_reckoning == "model", gains.blend_s],
                            dtype=float)
        self._out = np.zeros(12)
        self.accepted_fixes = 0
        self._book = Ledger(extra=GNSS_COUNTERS)

    @property
    def t(self) -> float:
        """Time of the last output."""
        return float(self._f[F_T])

    @property
    def x(self) -> np.ndarray:
        """The correction filter's state [dp_N, dp_E, d_1, d_2] (a view)."""
        return self._f[F_X:F_X + 4]

    @x.setter
    def x(self, value: np.ndarray) -> None:
        self._f[F_X:F_X + 4] = value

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
        out.update({k: own[k] for k in GNSS_COUNTERS})
        return out

    def _estimate(self, t: float) -> Estimate:
        x, f = self.pch._x.copy(), self._f
        x[0] = f[F_PDR] + f[F_SHOWN]
        x[1] = f[F_PDR + 1] + f[F_SHOWN + 1]
        return Estimate(t, x[:6], x[6:])

    def _predict(self, dt: float, G: np.ndarray) -> None:
        """Move (dp, d) on by dt, with G the integral of the drift rotation over the interval
        (dp += G d); process noise of the random walks of d and dp (G / dt as the mean rotation)."""
        if dt <= 0:
            return
        F = np.eye(4)
        F[:2, 2:] = G
        q, qp = self.k.drift_accel_psd, self.k.pos_psd
        Rm = G / dt
        Q = np.zeros((4, 4))
        Q[:2, :2] = np.eye(2) * (qp * dt + q * dt ** 3 / 3)
        Q[:2, 2:] = Rm * (q * dt ** 2 / 2)
        Q[2:, :2] = Q[:2, 2:].T
        Q[2:, 2:] = np.eye(2) * (q * dt)
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + Q

    def _take_fix(self, f: PositionFix) -> None:
        """One fix through ``_fix``; a GNSS fix is also counted on its own."""
        take_fix(self, f, self._fix)

    def _fix(self, f: PositionFix) -> None:
        n = self._book.n
        h = self._hist.at(f.t_meas)
        if h is None or not all_finite(f.position):
            n["rejected_fixes"] += 1            # too old for the history, or malformed
            return
        if f.t_meas < self.t_fix - 1e-9:
            n["rejected_fixes"] += 1            # older than the correction state
            n["out_of_order"] += 1
            return
        if not self._book.is_new(f):            # a repeat of the last fix taken
            n["rejected_fixes"] += 1
            return
        p_dr, gamma = h[:2], h[2:]
        x_save, P_save = self.x.copy(), self.P.copy()
        self._predict(f.t_meas - self.t_fix, (gamma - self._f[F_GAMMA_FIX:F_GAMMA_FIX + 4]).reshape(2, 2))
        innov = f.position[:2] - (p_dr + self.x[:2])
        S = self.P[:2, :2] + np.eye(2) * max(f.sigma, 1e-3) ** 2
        S_inv = np.linalg.inv(S)
        if float(innov @ S_inv @ innov) > self.k.gate_chi2:
            self.x, self.P = x_save, P_save     # reject: leave the filter as it was
            n["rejected_fixes"] += 1
            return
        K = self.P[:, :2] @ S_inv
        self.x = self.x + K @ innov
        self.P = self.P - K @ self.P[:2, :]
        self.P = 0.5 * (self.P + self.P.T)
        self.t_fix = f.t_meas
        self._f[F_GAMMA_FIX:F_GAMMA_FIX + 4] = gamma
        self._book.taken(f)
        self.accepted_fixes += 1

    def update(self, t: float, samples: Sequence[SensorSample], tau: np.ndarray) -> Estimate:
        if self._book.going_back(t, self.t, samples):
            return self._estimate(self.t)
        samples = self._book.release(samples)
        fixes = [s for s in samples if isinstance(s, FIX_TYPES)]
        if fixes:
            fixes = self._book.admit(fixes)
            others = [s for s in samples if not isinstance(s, FIX_TYPES)]
        else:
            others = samples
        pch = self.pch
        tau_ok = pch._take(t, others, tau)
        # the PCH prediction to t (none if its time went back), dead reckoning, the correction
        # now, and (no fixes) the blend and the output: one compiled call
        kernel_tau, t_end = (pch._book._tau, pch.t) if tau_ok is None else (tau_ok, float(t))
        f, out = self._f, self._out
        args = (pch._x, pch.t, t_end, kernel_tau, pch._c, pch._dep_m, pch._ins_m, float(t), f, self._cf)
        if not fixes:
            pch.t = float(fused_tick(*args, ADVANCE | BLEND, out))
            self._hist.append(pch.t, f[F_PDR:F_GAMMA + 4])
        else:
            pch.t = float(fused_tick(*args, ADVANCE, out))
            self._hist.append(pch.t, f[F_PDR:F_GAMMA + 4])
            for fix in fixes:
                self._take_fix(fix)
            fused_tick(*args, BLEND, out)
        x = out.copy()                                    # one array; eta, nu are views of it
        return Estimate(t, x[:6], x[6:])
