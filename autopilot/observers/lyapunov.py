"""Lyapunov observer for position fixes + attitude (section 6.6.2, Proposition 6.1), run as a
continuous-discrete observer.

States (thesis): x1 = eta, x2 = nu_e = J(y) nu (earth-frame velocity), x3 = b (bias), with
x_tilde = x_hat - x. Continuous form:
    x1_hat' = x2_hat + L1 x1_tilde
    x2_hat' = M*^-1 [J^-T tau + x3_hat - g* - C* x2_hat - D* x2_hat] + L2 x1_tilde,  L2 = -M*^-1 Lambda1
    x3_hat' = -T^-1 x3_hat + L3 x1_tilde
Errata handled: J^-1(y) tau -> J^-T(y) tau and g -> g* = J^-T g; V_dot has M* L2 (not Lambda2 L2);
sqrt(Lambda1 L1) is the root of a negative matrix (sqrt(-Lambda1 L1)); eq 6.37 makes L3 > 0
where stability needs L3 < 0. Proposition 6.1 also needs Psi_T > 0 with a non-zero lower bound;
MARES has no linear damping (Psi -> 0 at low speed) and a destabilising Munk moment, so eq 6.36
may have no finite Lambda3: the UGES claim is not assumed here.

How it runs here. The model prediction is done in body coordinates (nu_hat = J^-1 x2_hat,
b applied as J^T b exactly as in the plant), which is the same vector field. Position fixes
come every 1-10 s, late and sometimes missing, so the continuous injection L x1_tilde is
replaced by a correction at each fix: x_hat += K x1_tilde_meas, applied per translational axis
to (position, earth velocity, bias). The innovation is formed at the fix's own measurement
time (against the estimate buffered at t_meas); the correction K x1_tilde is then carried from
t_meas to now through the linear error chain, delta_now = A(t_now - t_meas) K x1_tilde, which
is exactly what re-predicting the (position, velocity, bias) chain from t_meas gives. Depth
(10 Hz) is corrected the same way; attitude (50 Hz) by continuous injection at the INS rate.

Gains (how they are chosen): per axis, the error chain x1' = x2, m x2' = x3 - psi x2,
x3' = -x3/T with psi = 0 (no linear damping, the errata's worst case) is discretised over the
nominal period Ts of that measurement, and K places the discrete error poles at
exp(-lambda_i Ts) (scipy.signal.place_poles on the dual system). The observer is then
exponentially stable for the linear chain with rate min(lambda); ``decay_rates`` reports it,
and the tests fit the decay of a noise-free run against it.

Current and bias: x3 is the current bias b of eq 2.16 (an earth-frame force on x, y, z, with
the observer's own time constant ``bias_T``), estimated from the fixes and the depth; the NED
current velocity of the plant (``plant_sim.current``) is not modelled (b absorbs its drag), nor
are the INS biases (the attitude is corrected towards the INS attitude).

Inputs from a bus follow the rules of ``base`` (``counters()``): the INS channel holds its newest
sample by t_meas, a depth sample older than (or repeating) the newest depth taken is ignored
rather than applied, samples with a non-finite t_meas or value are rejected, a call with time
going back returns x_hat unchanged and keeps its samples (fixes included) for the next call, a
non-finite tau is replaced by the last finite one. Late fixes keep the latency handling above.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from auv.vehicle.messages import BeaconFix, DepthSample, InsSample, SensorSample
from auv.vehicle.model import VehicleModel

from .base import Estimate, FixBookkeeping, History, Ledger, all_finite
from .predict import NO_SAMPLE, lyapunov_advance, lyapunov_constants


def chain_matrices(m: float, T: float, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete (A, C) of the per-axis error chain (position, velocity, bias) over Ts."""
    F = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0 / m], [0.0, 0.0, -1.0 / T]])
    from scipy.linalg import expm          # here: scipy.linalg costs 0.5 s of every start
    return expm(F * Ts), np.array([[1.0, 0.0, 0.0]])


def chain_transition(m: float, T: float, s: float) -> np.ndarray:
    """A(s) = expm(F s) of ``chain_matrices`` in closed form (x3 decays as e^{-s/T}, x2 and x1
    integrate it): what a correction made s seconds ago has become now."""
    e = math.exp(-s / T)
    return np.array([[1.0, s, T / m * (s - T * (1.0 - e))],
                     [0.0, 1.0, T / m * (1.0 - e)],
                     [0.0, 0.0, e]])


def _rotations(phi: float, theta: float, psi: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """J1 (eq 2.3, row-major 9) and J2 (eq 2.5, corrected; row-major 9) as float tuples."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    tt = math.tan(theta)
    return ((cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st,
             sp * ct, cp * cf + sf * st * sp, -cp * sf + sp * cf * st,
             -st, ct * sf, cf * ct),
            (1.0, sf * tt, cf * tt, 0.0, cf, -sf, 0.0, sf / ct, cf / ct))


def chain_gain(m: float, T: float, Ts: float, rates: tuple[float, float, float]) -> np.ndarray:
    """Correction gain K (3,) placing the discrete error poles of (I - K C) A at exp(-rate Ts)."""
    A, C = chain_matrices(m, T, Ts)
    poles = np.exp(-np.asarray(rates) * Ts)
    # error after predict-then-correct: e+ = (I - K C) A e; eig((I - K C) A) = eig(A - (A K') C)...
    # place eig(A^T - C^T G^T) then K = A^-1 G (so that (I - K C) A = A - G C)
    from scipy.signal import place_poles     # at gain design only: scipy.signal costs ~1.5 s to import
    G = place_poles(A.T, C.T, poles).gain_matrix.T[:, 0]
    return np.linalg.solve(A, G)


def spectral_radius(m: float, T: float, Ts: float, K: np.ndarray) -> float:
    A, C = chain_matrices(m, T, Ts)
    return float(np.abs(np.linalg.eigvals((np.eye(3) - np.outer(K, C[0])) @ A)).max())


@dataclass(frozen=True)
class LyapunovGains:
    fix_rate_hz: float = 1.0                     # nominal fix rate the gains are designed for
    fix_rates: tuple = (0.6, 0.4, 0.1)           # 1/s, desired error decay rates (pos, vel, bias)
    depth_rates: tuple = (2.0, 1.0, 0.1)         # 1/s, for the 10 Hz depth channel
    att_rate: float = 10.0                       # 1/s, attitude correction at the INS rate
    rate_rate: float = 10.0                      # 1/s, body-rate correction from the INS gyros
    bias_T: float = 100.0                        # s, T of eq 2.16 in the observer's bias model
    history_s: float = 20.0
    h_max: float = 0.02                          # s, prediction sub-step


class LyapunovObserver(FixBookkeeping):
    """Continuous-discrete Lyapunov observer (see module doc); uses fixes, depth, attitude."""

    def __init__(self, model: VehicleModel, gains: LyapunovGains, eta0: np.ndarray,
                 nu0: np.ndarray | None = None, t0: float = 0.0, use_gyro: bool = True) -> None:
        self.model = model
        self.k = gains
        self._x = np.zeros(18)                     # [eta_hat, nu_hat, b_hat]: the kernel's state
        self.eta = eta0
        if nu0 is not None:
            self.nu = nu0
        self.t = float(t0)
        self.use_gyro = use_gyro
        M = model.M
        m_h = 0.5 * (M[0, 0] + M[1, 1])
        self.K_fix = chain_gain(m_h, gains.bias_T, 1.0 / gains.fix_rate_hz, gains.fix_rates)
        self.K_depth = chain_gain(M[2, 2], gains.bias_T, 0.1, gains.depth_rates)
        self._hist = History(self.t, self.eta[:3], gains.history_s)
        self.accepted_fixes = 0
        self._ins: InsSample | None = None
        self._n_gated = 0
        self._book = Ledger()
        self._c = lyapunov_constants(model, gains.att_rate, gains.rate_rate, use_gyro, gains.bias_T, gains.h_max)
        self._ins_m = np.array([NO_SAMPLE] + [0.0] * 6)   # the INS held: t_meas, euler (3), omega (3)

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
        return self._x[6:12].copy()

    @nu.setter
    def nu(self, value: np.ndarray) -> None:
        self._x[6:12] = np.asarray(value, dtype=float).reshape(6)

    @property
    def b(self) -> np.ndarray:
        """b_hat, the bias force of eq 2.16 (a copy)."""
        return self._x[12:].copy()

    @b.setter
    def b(self, value: np.ndarray) -> None:
        self._x[12:] = np.asarray(value, dtype=float).reshape(6)

    def decay_rates(self) -> dict[str, float]:
        """Slowest designed error decay rate of each channel (1/s)."""
        return {"fix": min(self.k.fix_rates), "depth": min(self.k.depth_rates)}

    def _correct_axes(self, axes: list[int], innov: np.ndarray, K: np.ndarray,
                      latency: float = 0.0) -> None:
        """x_hat += A(latency) K x1_tilde on translational axes (position, earth velocity, bias)."""
        x = self._x
        R, _ = _rotations(*x[3:6].tolist())
        nu1 = x[6:9].tolist()
        v_e = [R[3 * i] * nu1[0] + R[3 * i + 1] * nu1[1] + R[3 * i + 2] * nu1[2] for i in range(3)]
        for a, r in zip(axes, innov):
            d = K * r                                      # x3 is a force (m x2' = x3)
            if latency > 0:
                d = chain_transition(self.model.M[a, a], self.k.bias_T, latency) @ d
            x[a] += d[0]
            v_e[a] += d[1]
            x[12 + a] += d[2]
        for i in range(3):                                 # nu1 = J1^T v_e
            x[6 + i] = R[i] * v_e[0] + R[3 + i] * v_e[1] + R[6 + i] * v_e[2]

    def _feed(self, samples) -> None:
        n = self._book.n
        for s in self._book.admit(samples):
            if isinstance(s, BeaconFix):
                if not all_finite(s.position) or s.t_meas < self._hist.oldest:
                    n["rejected_fixes"] += 1
                    continue
                innov = s.position[:2] - self._hist.at(s.t_meas)[:2]
                # outlier gate; after 3 rejections in a row the estimate, not the fixes, is
                # presumed wrong and the next fix is taken (re-acquisition)
                if np.linalg.norm(innov) > 5.0 * s.sigma + 3.0 and self._n_gated < 3:
                    n["rejected_fixes"] += 1
                    self._n_gated += 1
                    continue
                self._n_gated = 0
                self._correct_axes([0, 1], innov, self.K_fix, latency=max(self.t - s.t_meas, 0.0))
                self.accepted_fixes += 1
            elif isinstance(s, DepthSample):
                p_then = self._hist.at(s.t_meas) if math.isfinite(s.depth) else None
                if p_then is None:
                    n["rejected_samples"] += 1              # malformed, or older than the history
                elif self._book.take_new(s):
                    self._correct_axes([2], np.array([s.depth - p_then[2]]), self.K_depth)
            elif isinstance(s, InsSample):
                m = (*s.euler.ravel().tolist(), *s.omega.ravel().tolist())
                if len(m) != 6 or not all(map(math.isfinite, m)):
                    n["rejected_samples"] += 1
                elif self._book.take_new(s):
                    self._ins = s
                    self._ins_m = np.array((s.t_meas, *m), dtype=float)

    def update(self, t: float, samples: Sequence[SensorSample], tau: np.ndarray) -> Estimate:
        """Apply the new samples, predict to time t with the applied tau held, return x_hat.
        With t earlier than self.t: x_hat unchanged, the samples are applied at the next call."""
        if self._book.going_back(t, self.t, samples):
            return self._estimate()
        tau = self._book.finite_tau(tau)
        self._feed(self._book.release(samples))
        if self.t < t - 1e-12:
            self._advance(t, tau)
        self._hist.append(self.t, self._x[:3])
        return self._estimate()

    def _estimate(self) -> Estimate:
        x = self._x[:12].copy()                            # one array; eta, nu are views of it
        return Estimate(self.t, x[:6], x[6:])

    def _advance(self, t: float, tau: np.ndarray) -> None:
        """Forward-Euler sub-steps of at most h_max to t: eta' = J(eta) nu (+ the attitude
        injection), nu' of eq 2.15 with the bias force J^T b (+ the rate injection),
        b' = -b / T: one call of the compiled kernel ``predict.lyapunov_advance`` (the same
        equations as ``VehicleModel.nu_dot``)."""
        tau = tau if type(tau) is np.ndarray else np.array(tau, dtype=float)
        self.t = float(lyapunov_advance(self._x, self.t, float(t), tau, self._c, self._ins_m))
