"""Extended Kalman filter baseline on the same model and sensors (what most users reach for).

State x = [eta (6), nu (6), b_att (3), b_vel (3)]: pose, body velocities, and the INS attitude
and body-velocity biases (``sensors.ins``: first-order Gauss-Markov, sigma 0.002 rad / 0.005 m/s,
T 600 s), modelled as augmented states b' = -b / T + w, E[w w^T] = 2 sigma^2 / T, so the
INS measures z_att = eta2 + b_att + v, z_vel = nu1 + b_vel + v with the white noise alone as R.
(Treating the bias as white noise, as before, left the covariance of phi/theta/psi at ~0.65 mrad
while the errors were 2.1 / 1.25 / 3.25 mrad: heading NEES ~25.) The gyro bias (0.0005 rad/s)
is left in r_rate. Prediction: the nominal model (eq 2.14-2.15) with forward Euler, covariance
with the numerical Jacobian of that vector field (the bias blocks are diagonal). Updates: INS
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

from dataclasses import dataclass
from typing import Sequence

import math

import numpy as np
from numba import njit

from vehicle.dynamics import body_accel, matvec
from vehicle.kinematics import J, wrap_angle
from vehicle.messages import DepthSample, InsSample, PositionFix, SensorSample
from vehicle.model import VehicleModel

from .base import FIX_TYPES, Estimate, FixBookkeeping, History, Ledger, take_fix


@njit(cache=True)
def _f_kernel(x, tau, M_inv, M_RB, M_A, D_derivs, WB, rW):
    """[J(eta) nu; nu_dot] of eqs 2.14-2.15 (no bias, no current): the EKF's vector field."""
    eta = x[:6]
    nu = np.ascontiguousarray(x[6:])
    ct = math.cos(eta[4])
    r3 = np.array([-math.sin(eta[4]), ct * math.sin(eta[3]), ct * math.cos(eta[3])])
    out = np.empty(12)
    out[:6] = matvec(J(np.ascontiguousarray(eta)), nu)
    out[6:] = body_accel(M_inv, M_RB, M_A, D_derivs, WB, rW, r3, nu, tau, np.zeros(3))
    return out


@njit(cache=True)
def _jacobian_kernel(x, tau, M_inv, M_RB, M_A, D_derivs, WB, rW):
    f0 = _f_kernel(x, tau, M_inv, M_RB, M_A, D_derivs, WB, rW)
    A = np.empty((12, 12))
    for i in range(12):
        xp = x.copy()
        xp[i] += 1e-6
        A[:, i] = (_f_kernel(xp, tau, M_inv, M_RB, M_A, D_derivs, WB, rW) - f0) / 1e-6
    return f0, A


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
class EKF(FixBookkeeping):
    def __init__(self, model: VehicleModel, gains: EKFGains, eta0: np.ndarray,
                 nu0: np.ndarray | None = None, t0: float = 0.0) -> None:
        self.model = model
        self.k = gains
        self.x = np.concatenate([eta0, np.zeros(6) if nu0 is None else nu0, np.zeros(6)]).astype(float)
        (sa, Ta), (sv, Tv) = gains.bias_att, gains.bias_vel
        self.P = np.diag([*gains.p0, *[sa ** 2] * 3, *[sv ** 2] * 3])
        self.Qc = np.diag([*gains.q_eta, *gains.q_nu, *[2 * sa ** 2 / Ta] * 3, *[2 * sv ** 2 / Tv] * 3])
        self._bias_rate = np.array([1.0 / Ta] * 3 + [1.0 / Tv] * 3)      # 1/T of the bias states
        self.nis_sum = {"ins": 0.0, "depth": 0.0, "fix": 0.0}
        self.nis_count = {"ins": 0, "depth": 0, "fix": 0}
        self.t = float(t0)
        self._hist = History(self.t, self.x[:2], gains.history_s)
        self.accepted_fixes = 0
        self._book = Ledger(extra=("late_dropped", "gnss_accepted", "gnss_rejected"))

    def _f_and_jacobian(self, x: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = self.model
        return _jacobian_kernel(np.ascontiguousarray(x, dtype=float), np.asarray(tau, dtype=float),
                                m.M_inv, m.M_RB, m.M_A, m.params.D_derivs, m.WB, m.rW)

    def _update(self, z: np.ndarray, H: np.ndarray, R: np.ndarray, innov: np.ndarray,
                gate: bool = False, channel: str = "ins") -> bool:
        PHt = self.P @ H.T
        S = H @ PHt + R
        S_inv = np.linalg.inv(S)
        nis = float(innov @ S_inv @ innov)
        if gate and nis > self.k.gate_chi2:
            return False
        self.nis_sum[channel] += nis
        self.nis_count[channel] += 1
        K = PHt @ S_inv
        self.x = self.x + K @ innov
        self.x[3:6] = wrap_angle(self.x[3:6])
        I_KH = np.eye(N_X) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T          # Joseph form
        return True

    def _predict_to(self, t: float, tau: np.ndarray) -> None:
        """x' = f(x, tau), b' = -b / T and P' = F P F^T + Qc dt over dt = t - self.t (one Euler
        step; the bias blocks of F are 1 - dt / T)."""
        dt = t - self.t
        if dt > 0:
            f0, A = self._f_and_jacobian(self.x[:12], tau)
            F = np.eye(N_X)
            F[:12, :12] += A * dt
            F[12:, 12:] -= np.diag(self._bias_rate * dt)
            self.x[:12] = self.x[:12] + dt * f0
            self.x[12:] = self.x[12:] * (1.0 - self._bias_rate * dt)
            self.x[3:6] = wrap_angle(self.x[3:6])
            self.P = F @ self.P @ F.T + self.Qc * dt
            self.t = t

    @property
    def sigma(self) -> np.ndarray:
        """1-sigma of the state (N_X,): sqrt of the covariance diagonal."""
        return np.sqrt(np.diag(self.P))

    @staticmethod
    def _values(s: InsSample | DepthSample) -> np.ndarray:
        """The measured vector z: INS [euler, omega, velocity] or depth [z]."""
        if isinstance(s, InsSample):
            return np.concatenate([s.euler, s.omega, s.velocity])
        return np.array([s.depth])

    def _measurement(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(innovation, H, R) of an INS (9,) or depth (1,) measurement z at the current x."""
        k = self.k
        if z.size == 1:
            H = np.zeros((1, N_X))
            H[0, 2] = 1.0
            return np.array([z[0] - self.x[2]]), H, np.array([[k.r_depth]])
        H = np.zeros((9, N_X))
        H[0:3, 3:6] = H[0:3, 12:15] = np.eye(3)                 # attitude + its bias
        H[3:6, 9:12] = np.eye(3)
        H[6:9, 6:9] = H[6:9, 15:18] = np.eye(3)                 # body velocity + its bias
        innov = z - H @ self.x
        innov[:3] = wrap_angle(innov[:3])
        return innov, H, np.diag([k.r_att] * 3 + [k.r_rate] * 3 + [k.r_vel] * 3)

    def _sample(self, s: InsSample | DepthSample, t: float, tau: np.ndarray) -> None:
        """Predict to s.t_meas (at most t) and apply s there, or at the filter time if late."""
        book = self._book
        z = self._values(s)
        if not np.all(np.isfinite(z)):
            book.n["rejected_samples"] += 1
            return
        if not book.is_new(s):
            return
        if s.t_meas > self.t:
            self._predict_to(min(s.t_meas, t), tau)
        elif self.t - s.t_meas > self.k.max_age:
            book.n["late_dropped"] += 1
            return
        innov, H, R = self._measurement(z)
        self._update(z, H, R, innov, channel="ins" if z.size > 1 else "depth")
        book.taken(s)

    def _fix(self, s: PositionFix) -> None:
        """A beacon or GNSS fix: horizontal position, its sigma, the chi-square gate."""
        take_fix(self, s, self._fix_update)

    def _fix_update(self, s: PositionFix) -> None:
        if not np.all(np.isfinite(s.position)) or s.t_meas < self._hist.oldest:
            self._book.n["rejected_fixes"] += 1
            return
        H = np.zeros((2, N_X))
        H[0, 0] = H[1, 1] = 1.0
        innov = s.position[:2] - self._hist.at(s.t_meas)
        if self._update(s.position[:2], H, np.eye(2) * max(s.sigma, 1e-3) ** 2, innov, gate=True,
                        channel="fix"):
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
        for s in sorted(todo, key=lambda s: t if isinstance(s, FIX_TYPES) else min(s.t_meas, t)):
            if isinstance(s, FIX_TYPES):
                self._predict_to(t, tau)
                self._fix(s)
            elif isinstance(s, (InsSample, DepthSample)):
                self._sample(s, t, tau)
        self._predict_to(t, tau)
        self._hist.append(self.t, self.x[:2])
        return Estimate(self.t, self.x[:6].copy(), self.x[6:12].copy())
