"""Extended Kalman filter baseline on the same model and sensors (what most users reach for).

State x = [eta (6), nu (6), b_att (3), b_vel (3)]: pose, body velocities, and the INS attitude
and body-velocity biases (``sensors.ins``: first-order Gauss-Markov, sigma 0.002 rad / 0.005 m/s,
T 600 s), modelled as augmented states b' = -b / T + w, E[w w^T] = 2 sigma^2 / T, so the
INS measures z_att = eta2 + b_att + v, z_vel = nu1 + b_vel + v with the white noise alone as R.
(Treating the bias as white noise, as before, left the covariance of phi/theta/psi at ~0.65 mrad
while the errors were 2.1 / 1.25 / 3.25 mrad: heading NEES ~25.) The gyro bias (0.0005 rad/s)
is left in r_rate. Prediction: the nominal model (eq 2.14-2.15) with forward Euler, covariance
with the analytic Jacobian of that vector field (``f_and_jacobian``, tested against a central
finite difference; the bias blocks are diagonal), all in one compiled call per step
(``kernels.ekf_predict``); the Kalman update is compiled too (``kernels.kf_update``: Joseph
form; H of the INS, depth and fix channels, rows of ones, built once). Updates: INS
(attitude, rates, body velocity), depth, beacon fixes (horizontal position). GNSS fixes (at the
surface) are taken exactly as beacon fixes, with their own sigma, and are also counted in
``gnss_accepted`` / ``gnss_rejected``. Beacon latency is
handled the same way as in the fused observer (innovation against the estimate buffered at
t_meas), and fixes go through a chi-square gate, so the comparison is about the estimator, not
the bookkeeping. ``nis_sum`` / ``nis_count`` accumulate the normalised innovation squared
nu^T S^-1 nu per channel ("ins", "depth", "fix": accepted fixes) for consistency checks.

Current and force bias: the model has neither the ocean-current bias b of eq 2.16 nor the NED
current velocity of the plant (``plant_sim.current``); both act on the dynamics only, and the
INS body velocity (DVL-aided, over ground) is measured at 50 Hz, so they enter through the
velocity process noise q_nu (a steady b of 4 N is a 0.004 m/s^2 model error against q_nu).

Time of the INS and depth updates: each is applied at its own measurement time. The samples
are taken in t_meas order; before each one the filter predicts from its time t_f to t_meas
(when t_meas > t_f; a t_meas later than the call's t counts as t), then updates, and at the end
predicts to t. A late sample (t_meas < t_f, e.g. after a sample of another channel moved the
filter on, or after the previous call) is applied at t_f if t_f - t_meas <= ``max_age``, else
dropped (``late_dropped``). Beacon fixes are applied at the call's t, in arrival order, against
the estimate buffered at their t_meas. The other input rules (``counters()``) are those of
``base``: per channel a sample older than, or repeating, the newest taken is ignored; non-finite
t_meas or values are rejected; a call with time going back returns x_hat unchanged and keeps
its samples for the next call; a non-finite tau is replaced by the last finite one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from auv.vehicle.messages import DepthSample, InsSample, PositionFix, SensorSample
from auv.vehicle.model import VehicleModel

from .base import FIX_TYPES, Estimate, FixBookkeeping, History, Ledger, all_finite, take_fix


class ModelConstants:
    """What ``f_and_jacobian`` needs of a VehicleModel, as floats: M, M^-1 by rows, M by
    columns, the drag derivatives by rows, W - B and r_g W - r_b B."""

    def __init__(self, model: VehicleModel) -> None:
        M = np.asarray(model.M, dtype=float)
        self.M_rows = tuple(tuple(r) for r in M.tolist())
        self.M_cols = tuple(tuple(c) for c in M.T.tolist())
        self.M_inv = np.ascontiguousarray(model.M_inv, dtype=float)
        self.M_inv_rows = tuple(tuple(r) for r in self.M_inv.tolist())
        self.D_rows = tuple(tuple(r) for r in np.asarray(model.params.D_derivs, dtype=float).tolist())
        self.WB = float(model.WB)
        self.rW = tuple(map(float, model.rW))
        self.M = np.ascontiguousarray(M)
        self.D = np.ascontiguousarray(model.params.D_derivs, dtype=float)


def f_and_jacobian(x: Sequence[float], tau: Sequence[float], c: ModelConstants,
                   full: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """f(x) = [J(eta) nu; M^-1 (tau - C(nu) nu - D(nu) nu - g(eta))] (eqs 2.14-2.15, no bias,
    no current) at x = [eta, nu] (12 floats) and its Jacobian A = df/dx (12 x 12):
    - d(J1 nu1)/d(phi, theta, psi) = (J1 (e1 x nu1), J1 (k x nu1), e3 x (J1 nu1)), k = (0, c phi,
      -s phi) (J1 = Rz(psi) Ry(theta) Rx(phi), eq 2.3); d(J2 nu2)/d(phi, theta) with tan' = 1/c^2
      and (1/c)' = s/c^2 (eq 2.5); d(J nu)/d nu = J;
    - d nu_dot/d eta = -M^-1 dg/d(phi, theta) (eq 5.5);
    - d nu_dot/d nu = -M^-1 (dc/dnu + dd/dnu) (``kernels.ekf_nu_terms``).
    With ``full`` False, f[6:] is tau - g(eta) and the lower rows of A hold dg/d(phi, theta) in
    columns 3-4 and nothing else. The compiled ``kernels.ekf_field`` and ``ekf_nu_terms``
    compute it (the EKF's prediction, ``kernels.ekf_predict``, calls the same two)."""
    from .kernels import ekf_field, ekf_nu_terms   # here: numba costs ~0.35 s of a start without the EKF
    xa = np.array(x[:12], dtype=float)
    f, A = np.zeros(12), np.zeros((12, 12))
    ekf_field(xa, np.array(tau, dtype=float), c.WB, np.array(c.rW), f, A)
    if full:
        ekf_nu_terms(xa, f, A, c.M, c.M_inv, c.D)
    return f, A


@dataclass(frozen=True)
class EKFGains:
    q_eta: tuple = (1e-4, 1e-4, 1e-4, 1e-5, 1e-5, 1e-5)   # process noise PSD, position/angles
    q_nu: tuple = (1e-2, 1e-2, 1e-2, 1e-3, 1e-3, 1e-3)    # process noise PSD, velocities
    r_att: float = 0.002 ** 2                              # rad^2, INS attitude white noise
    r_rate: float = 0.0012 ** 2                            # (rad/s)^2 (noise + gyro bias)
    r_vel: float = 0.01 ** 2                               # (m/s)^2, INS velocity white noise
    r_depth: float = 0.05 ** 2                             # m^2
    bias_att: tuple = (0.002, 600.0)                       # (sigma rad, T s) of the INS attitude bias
    bias_vel: tuple = (0.005, 600.0)                       # (sigma m/s, T s) of the INS velocity bias
    gate_chi2: float = 13.8
    p0: tuple = (25.0, 25.0, 1.0, 0.01, 0.01, 0.05, 0.1, 0.1, 0.1, 0.01, 0.01, 0.01)
    history_s: float = 20.0
    max_age: float = 0.5                                   # s, older late INS/depth samples are dropped


N_X = 18                                                   # eta, nu, b_att, b_vel


def _selection(pairs: Sequence[tuple[int, ...]]) -> np.ndarray:
    """The measurement matrix H with H[i, j] = 1 for every state j of pairs[i] (zero elsewhere)
    as ``kernels.kf_update`` takes it: row i's states, ascending, -1 padded."""
    cols = np.full((len(pairs), max(map(len, pairs))), -1, dtype=np.int64)
    for i, js in enumerate(pairs):
        cols[i, :len(js)] = sorted(js)
    return cols


def selection_matrix(cols: np.ndarray) -> np.ndarray:
    """The dense H (m x N_X) of a ``_selection``."""
    H = np.zeros((cols.shape[0], N_X))
    for i, js in enumerate(cols):
        H[i, js[js >= 0]] = 1.0
    return H


class EKF(FixBookkeeping):
    def __init__(self, model: VehicleModel, gains: EKFGains, eta0: np.ndarray,
                 nu0: np.ndarray | None = None, t0: float = 0.0) -> None:
        from . import kernels                  # here: numba costs ~0.35 s of a start without the EKF
        self._kf_update, self._ekf_predict = kernels.update_step, kernels.predict_step
        self._ekf_ins_update = kernels.ins_update_step
        self.model = model
        self.k = gains
        self.x = np.concatenate([eta0, np.zeros(6) if nu0 is None else nu0, np.zeros(6)]).astype(float)
        (sa, Ta), (sv, Tv) = gains.bias_att, gains.bias_vel
        self.P = np.diag([*gains.p0, *[sa ** 2] * 3, *[sv ** 2] * 3])
        self.Qc = np.diag([*gains.q_eta, *gains.q_nu, *[2 * sa ** 2 / Ta] * 3, *[2 * sv ** 2 / Tv] * 3])
        self._Qc_diag = np.ascontiguousarray(np.diag(self.Qc))
        self._bias_rate = np.array([1.0 / Ta] * 3 + [1.0 / Tv] * 3)      # 1/T of the bias states
        self.nis_sum = {"ins": 0.0, "depth": 0.0, "fix": 0.0}
        self.nis_count = {"ins": 0, "depth": 0, "fix": 0}
        self.t = float(t0)
        self._hist = History(self.t, self.x[:2], gains.history_s)
        self.accepted_fixes = 0
        self._book = Ledger(extra=("late_dropped", "gnss_accepted", "gnss_rejected"))
        self._mc = ModelConstants(model)
        # measurement matrices: INS [attitude + its bias, rates, body velocity + its bias], depth, fix
        self._H_ins = _selection([(3 + i, 12 + i) for i in range(3)] + [(9 + i,) for i in range(3)]
                                 + [(6 + i, 15 + i) for i in range(3)])
        self._R_ins = np.array([gains.r_att] * 3 + [gains.r_rate] * 3 + [gains.r_vel] * 3)
        self._H_depth = _selection([(2,)])
        self._R_depth = np.array([gains.r_depth])
        self._H_fix = _selection([(0,), (1,)])
        # work arrays of the kernels (they allocate nothing): predict f, A, F, F P; per update
        # size m P H^T, S, [S | (P H^T)^T | innov], K S
        self._rW = np.array(self._mc.rW)
        self._innov_ins = np.zeros(9)
        self._work_predict = (kernels.F_COLS, np.zeros(12), np.zeros((12, 12)), np.zeros((N_X, N_X)),
                              np.zeros((N_X, N_X)))
        self._work_update = {m: (np.zeros((N_X, m)), np.zeros((m, m)), np.zeros((m, m + N_X + 1)),
                                 np.zeros((N_X, m))) for m in (1, 2, 9)}

    def _update(self, H: np.ndarray, R_diag: np.ndarray, innov: np.ndarray,
                gate: bool = False, channel: str = "ins") -> bool:
        """A Kalman update with H (a ``_selection``); False when the gate refused it."""
        nis = self._kf_update(self.x, self.P, H, R_diag, innov, self.k.gate_chi2 if gate else 0.0, 3, 6,
                        *self._work_update[H.shape[0]])
        return self._took(nis, channel)

    def _took(self, nis: float, channel: str) -> bool:
        """Count an update's NIS on its channel; False (nothing counted) for a gated one (< 0)."""
        if nis < 0.0:
            return False
        self.nis_sum[channel] += nis
        self.nis_count[channel] += 1
        return True

    def _predict_to(self, t: float, tau: np.ndarray) -> None:
        """x' = f(x, tau), b' = -b / T and P' = F P F^T + Qc dt over dt = t - self.t (one Euler
        step; the bias blocks of F are 1 - dt / T): one call of ``kernels.ekf_predict``."""
        dt = t - self.t
        if dt > 0:
            mc = self._mc
            self._ekf_predict(self.x, self.P, tau, dt, self._bias_rate, self._Qc_diag, mc.WB, self._rW,
                              mc.M, mc.M_inv, mc.D, *self._work_predict)
            self.t = t

    @property
    def sigma(self) -> np.ndarray:
        """1-sigma of the state (N_X,): sqrt of the covariance diagonal."""
        return np.sqrt(np.diag(self.P))

    def _sample(self, s: InsSample | DepthSample, t: float, tau: np.ndarray) -> None:
        """Predict to s.t_meas (at most t) and apply s there, or at the filter time if late."""
        book = self._book
        ins = isinstance(s, InsSample)
        if ins:
            e, w, v = s.euler, s.omega, s.velocity
            ok = e.shape == w.shape == v.shape == (3,) and all_finite(e, w, v)
        else:
            ok = math.isfinite(s.depth)
        if not ok:
            book.n["rejected_samples"] += 1
            return
        if not book.is_new(s):
            return
        if s.t_meas > self.t:
            self._predict_to(min(s.t_meas, t), tau)
        elif self.t - s.t_meas > self.k.max_age:
            book.n["late_dropped"] += 1
            return
        if ins:                     # innovation z - H x (the attitude part wrapped) and update
            self._took(self._ekf_ins_update(self.x, self.P, e, w, v, self._H_ins, self._R_ins,
                                            self._innov_ins, *self._work_update[9]), "ins")
        else:
            self._update(self._H_depth, self._R_depth, np.array([s.depth - self.x[2]]), channel="depth")
        book.taken(s)

    def _fix(self, s: PositionFix) -> None:
        """A beacon or GNSS fix: horizontal position, its sigma, the chi-square gate."""
        take_fix(self, s, self._fix_update)

    def _fix_update(self, s: PositionFix) -> None:
        if not all_finite(s.position) or s.t_meas < self._hist.oldest:
            self._book.n["rejected_fixes"] += 1
            return
        innov = s.position[:2] - self._hist.at(s.t_meas)
        r = max(s.sigma, 1e-3) ** 2
        if self._update(self._H_fix, np.array([r, r]), innov, gate=True, channel="fix"):
            self.accepted_fixes += 1
        else:
            self._book.n["rejected_fixes"] += 1

    def update(self, t: float, samples: Sequence[SensorSample], tau: np.ndarray) -> Estimate:
        """Apply each INS / depth sample at its t_meas and each fix at t (module doc), predict
        to t, return x_hat. With t earlier than self.t: x_hat unchanged, the samples are kept
        for the next call."""
        if self._book.going_back(t, self.t, samples):
            return Estimate(self.t, self.x[:6].copy(), self.x[6:12].copy())
        tau = self._book.finite_tau(tau)
        todo = self._book.admit(self._book.release(samples))
        # application time: t_meas for INS / depth (capped at t), t for fixes; stable, so equal
        # times keep the arrival order
        if len(todo) > 1:
            todo = sorted(todo, key=lambda s: t if isinstance(s, FIX_TYPES) else min(s.t_meas, t))
        for s in todo:
            if isinstance(s, FIX_TYPES):
                self._predict_to(t, tau)
                self._fix(s)
            elif isinstance(s, (InsSample, DepthSample)):
                self._sample(s, t, tau)
        self._predict_to(t, tau)
        self._hist.append(self.t, self.x[:2])
        x = self.x[:12].copy()                             # one array; eta, nu are views of it
        return Estimate(self.t, x[:6], x[6:])
