"""Extended Kalman filter baseline on the same model and sensors (what most users reach for).

State x = [eta (6), nu (6)]. Prediction: the nominal model (eq 2.14-2.15) with forward Euler,
covariance with the numerical Jacobian of that vector field. Updates: INS (attitude, rates,
body velocity), depth, beacon fixes (horizontal position). Beacon latency is handled the same
way as in the fused observer (innovation against the estimate buffered at t_meas), and fixes
go through a chi-square gate, so the comparison is about the estimator, not the bookkeeping.
"""
from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np
from numba import njit

from vehicle.dynamics import body_accel, matvec
from vehicle.kinematics import J, wrap_angle
from vehicle.messages import BeaconFix, DepthSample, InsSample
from vehicle.model import VehicleModel

from .base import Estimate, History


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
    q_eta: tuple = (1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6)   # process noise PSD, position/angles
    q_nu: tuple = (1e-2, 1e-2, 1e-2, 1e-3, 1e-3, 1e-3)    # process noise PSD, velocities
    r_att: float = 0.003 ** 2                              # rad^2 (noise + bias of the INS)
    r_rate: float = 0.0012 ** 2                            # (rad/s)^2
    r_vel: float = 0.012 ** 2                              # (m/s)^2
    r_depth: float = 0.05 ** 2                             # m^2
    gate_chi2: float = 13.8
    p0: tuple = (25.0, 25.0, 1.0, 0.01, 0.01, 0.05, 0.1, 0.1, 0.1, 0.01, 0.01, 0.01)
    history_s: float = 20.0


class EKF:
    def __init__(self, model: VehicleModel, gains: EKFGains, eta0: np.ndarray,
                 nu0: np.ndarray | None = None, t0: float = 0.0) -> None:
        self.model = model
        self.k = gains
        self.x = np.concatenate([eta0, np.zeros(6) if nu0 is None else nu0]).astype(float)
        self.P = np.diag(gains.p0)
        self.Qc = np.diag([*gains.q_eta, *gains.q_nu])
        self.t = float(t0)
        self._hist = History(self.t, self.x[:2], gains.history_s)
        self.rejected_fixes = 0
        self.n_rejected = 0

    def _f_and_jacobian(self, x: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = self.model
        return _jacobian_kernel(np.ascontiguousarray(x, dtype=float), np.asarray(tau, dtype=float),
                                m.M_inv, m.M_RB, m.M_A, m.params.D_derivs, m.WB, m.rW)

    def _update(self, z: np.ndarray, H: np.ndarray, R: np.ndarray, innov: np.ndarray,
                gate: bool = False) -> bool:
        S = H @ self.P @ H.T + R
        if gate and float(innov @ np.linalg.solve(S, innov)) > self.k.gate_chi2:
            return False
        K = self.P @ H.T @ np.linalg.inv(S)
        self.x = self.x + K @ innov
        self.x[3:6] = wrap_angle(self.x[3:6])
        I_KH = np.eye(12) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T          # Joseph form
        return True

    def update(self, t: float, samples, tau: np.ndarray) -> Estimate:
        dt = t - self.t
        if dt > 0:
            f0, A = self._f_and_jacobian(self.x, tau)
            F = np.eye(12) + A * dt
            self.x = self.x + dt * f0
            self.x[3:6] = wrap_angle(self.x[3:6])
            self.P = F @ self.P @ F.T + self.Qc * dt
            self.t = t
        k = self.k
        for s in samples:
            if isinstance(s, InsSample):
                z = np.concatenate([s.euler, s.omega, s.velocity])
                if not np.all(np.isfinite(z)):
                    self.n_rejected += 1
                    continue
                H = np.zeros((9, 12))
                H[0:3, 3:6] = np.eye(3)
                H[3:6, 9:12] = np.eye(3)
                H[6:9, 6:9] = np.eye(3)
                innov = z - H @ self.x
                innov[:3] = wrap_angle(innov[:3])
                R = np.diag([k.r_att] * 3 + [k.r_rate] * 3 + [k.r_vel] * 3)
                self._update(z, H, R, innov)
            elif isinstance(s, DepthSample):
                if not np.isfinite(s.depth):
                    self.n_rejected += 1
                    continue
                H = np.zeros((1, 12))
                H[0, 2] = 1.0
                self._update(np.array([s.depth]), H, np.array([[k.r_depth]]),
                             np.array([s.depth - self.x[2]]))
            elif isinstance(s, BeaconFix):
                if not np.all(np.isfinite(s.position)) or s.t_meas < self._hist.oldest:
                    self.rejected_fixes += 1
                    continue
                H = np.zeros((2, 12))
                H[0, 0] = H[1, 1] = 1.0
                innov = s.position[:2] - self._hist.at(s.t_meas)
                if not self._update(s.position[:2], H, np.eye(2) * max(s.sigma, 1e-3) ** 2, innov, gate=True):
                    self.rejected_fixes += 1
        self._hist.append(self.t, self.x[:2])
        return Estimate(self.t, self.x[:6].copy(), self.x[6:].copy())
