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

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from auv.vehicle.messages import InsSample, PositionFix, SensorSample

from .base import COUNTERS, FIX_TYPES, Estimate, History, Ledger, all_finite, take_fix
from .pch import PCHObserver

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
    """See the module doc. The per-tick work (dead reckoning, the history, the correction
    predicted to now, the blend) is scalar math on floats; the Kalman filter (x, P: numpy) runs
    at the fixes only."""

    def __init__(self, pch: PCHObserver, gains: FusedGains = FusedGains()) -> None:
        self.pch = pch
        self.k = gains
        self.t_fix = pch.t                                  # time of the correction state
        self.x = np.zeros(4)                                # [dp_N, dp_E, d_1, d_2]
        self.P = np.diag([gains.p0_pos] * 2 + [gains.p0_vel] * 2)
        self._p_dr = pch.eta[:2].tolist()                   # dead-reckoned position at self.t
        self._gamma = [0.0] * 4                             # integral of G(t) dt (2 x 2, flat)
        # history of [p_dr (2), Gamma (4)] for latency compensation
        self._hist = History(pch.t, np.array(self._p_dr + self._gamma), gains.history_s)
        self._gamma_fix = list(self._gamma)                 # Gamma at t_fix
        self._ins_origin: tuple[list, list] | None = None   # (position_dr, p_dr) at the first INS
        self._ins_last: InsSample | None = None
        self.accepted_fixes = 0
        self._shown = [0.0, 0.0]                            # correction in the output
        self._jump = [0.0, 0.0]                             # part of the fix steps not yet shown
        self.t = pch.t                                      # time of the last output
        self._book = Ledger(extra=GNSS_COUNTERS)
        self._body = gains.drift_frame == "body"
        self._model_dr = gains.dead_reckoning == "model"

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
        x = self.pch._x.copy()
        x[0] = self._p_dr[0] + self._shown[0]
        x[1] = self._p_dr[1] + self._shown[1]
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
        self._predict(f.t_meas - self.t_fix, (gamma - np.array(self._gamma_fix)).reshape(2, 2))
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
        self._gamma_fix = gamma.tolist()
        self._book.taken(f)
        self.accepted_fixes += 1

    def _correction_now(self) -> list[float]:
        """dp predicted from t_fix to the latest history time (dp + G d)."""
        g, gf = self._gamma, self._gamma_fix
        dp0, dp1, d0, d1 = self.x.tolist()
        return [dp0 + ((g[0] - gf[0]) * d0 + (g[1] - gf[1]) * d1),
                dp1 + ((g[2] - gf[2]) * d0 + (g[3] - gf[3]) * d1)]

    def _dead_reckon(self, t: float, step0: float, step1: float, psi: float, u: float,
                     v: float) -> None:
        """Move p_dr and Gamma from self.t to t (step: the PCH position's move over the tick;
        psi, u, v: the PCH heading and horizontal body velocity at t)."""
        dt = max(t - self.t, 0.0)
        c, s = math.cos(psi), math.sin(psi)               # R(psi_hat), once per tick
        g = self._gamma
        if self._body:                                    # G = R(psi_hat)
            self._gamma = [g[0] + c * dt, g[1] + -s * dt, g[2] + s * dt, g[3] + c * dt]
        else:                                             # G = I
            self._gamma = [g[0] + dt, g[1] + 0.0 * dt, g[2] + 0.0 * dt, g[3] + dt]
        p = self._p_dr
        if self._model_dr:
            self._p_dr = [p[0] + step0, p[1] + step1]
            return
        s_ins = self.pch.ins                              # newest INS taken by the PCH observer
        if s_ins is not None and s_ins is not self._ins_last and (
                self._ins_last is None or s_ins.t_meas > self._ins_last.t_meas) and all_finite(s_ins.position_dr):
            self._ins_last = s_ins
        ins = self._ins_last
        if ins is None:
            self._p_dr = [p[0] + step0, p[1] + step1]
            return
        vn, ve = c * u - s * v, s * u + c * v             # the PCH velocity (between INS samples)
        age = max(t - ins.t_meas, 0.0)
        dr = ins.position_dr[:2].tolist()
        if self._ins_origin is None:                      # p_dr moved on to t first
            self._ins_origin = (dr, [(p[0] + step0) - vn * age, (p[1] + step1) - ve * age])
        dr0, p0 = self._ins_origin
        self._p_dr = [p0[0] + (dr[0] - dr0[0]) + vn * age, p0[1] + (dr[1] - dr0[1]) + ve * age]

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
        p0, p1 = pch._x[:2].tolist()
        pch._step(t, others, tau)
        xl = pch._x.tolist()
        self._dead_reckon(t, xl[0] - p0, xl[1] - p1, xl[5], xl[6], xl[7])
        self._hist.append(pch.t, (*self._p_dr, *self._gamma))
        before = self._correction_now()
        for f in fixes:
            self._take_fix(f)
        target = self._correction_now() if fixes else before  # correction predicted to now
        # the step a fix makes is blended in over blend_s; the drift in between is not delayed
        a = 1.0 if self.k.blend_s <= 0 else min(1.0, max(0.0, t - self.t) / self.k.blend_s)
        j = self._jump
        self._jump = j = [(1.0 - a) * (j[0] + before[0] - target[0]),
                          (1.0 - a) * (j[1] + before[1] - target[1])]
        self._shown = sh = [target[0] + j[0], target[1] + j[1]]
        self.t = t
        xl[0] = self._p_dr[0] + sh[0]
        xl[1] = self._p_dr[1] + sh[1]
        x = np.array(xl)                                  # one array; eta, nu are views of it
        return Estimate(t, x[:6], x[6:])
