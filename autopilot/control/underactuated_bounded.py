"""Saturation-aware ("bounded") form of the underactuated PCH law of chapter 5.

Not in the thesis: our extension for a vehicle whose thrusters cannot meet the demand.

Why (diagnosed on the ch5_spiral run with a 1.5x current and on ch6_fused_1hz at r = 30 m,
see benchmarks/study_robustness.py): MARES turns with two tail thrusters 0.22 m apart, so its
largest yaw moment is N_max = 0.11 m x 91 N = 10 N m. The Munk moment of the added masses,
the yaw row of C(nu) nu (eq 2.11), is (m_v - m_u) u v = 41 kg x u v: at 1 m/s with a sway of
0.25 m/s (a lateral current force of 7 N gives that much) it exceeds N_max and is
destabilising. The thesis law (eq 5.15) then asks for up to q_ang pi = 150 N m of yaw; the allocator
clips it, the yaw loop becomes a bang-bang limit cycle (r = +-1 rad/s), the pitch loop
follows, and the C(nu) nu coupling of those rates pumps the unactuated, undamped roll
(restoring moment <= 1.4 N m) until the vehicle capsizes.

The bounded form keeps the structure of eq 5.15,
    G1 u = [g(eta) - D_a nu - J(eta)^T grad V(eta_t)]_actuated rows,
but shapes the potential with a bounded gradient (a "saturated PD" potential,
V = sum q k^2 log cosh(e / k), so grad V = q k tanh(e / k) -> q e for small errors, i.e. the
thesis law near the reference):
- the attitude gradients are bounded to a share ``alpha`` of the pitch / yaw moment the
  thrusters can give, leaving the damping D_a room to brake: no bang-bang;
- the horizontal position gradient is bounded (radially, keeping its direction) to a share
  of the surge authority, the depth gradient to a share of the heave authority;
- the errors are mapped to body forces through J(eta) at phi = 0 (roll-decoupled): with
  J(eta) itself a rolled vehicle turns the lateral position error into heave force
  (sin(phi) x the cross-track gradient) and the heading error into pitch moment
  (sin(phi) / cos(theta) x the yaw gradient), the heave / pitch thrusters then oscillate at
  the roll period and, through the C(nu) nu coupling, pump the undamped roll (observed:
  roll grew from 0.05 to capsize in 30 s with a 1 rad heading error and 30 m behind);
- a speed governor, extra surge damping d_speed (|u| - u_ok) above the speed at which the
  Munk moment of the current sway still fits in the yaw authority,
  u_ok = beta N_max / ((m_v - m_u) |v|): the vehicle slows down where it could not hold its
  heading, instead of losing it;
- a turn-rate governor, extra yaw damping d_rate (|r| - r_ok) above the turn rate whose
  steady sideslip (m_u u r = Y_vv v^2) would bring the Munk moment past beta N_max: at
  1 m/s MARES may turn at 0.13 rad/s, at 0.6 m/s at 0.5. A sharper turn at speed is
  self-reinforcing (sideslip -> Munk moment -> more turn) and ends in a spin: observed on the
  ch6 circle's approach before this governor. (Both governors are damping, which is passive:
  they only remove energy.)
Within the bounds it is the thesis law. The guidance of this form adds a path clock and a LOS
angle filter (autopilot/guidance/guidance.py: Pacing, HeadingFilter). It is not a proof of
stability: the criteria are measured on every chapter 5/6 scenario and the two runs above
(benchmarks/study_robustness.py) and tested on the two runs (tests/test_robustness.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from math import tanh

import numpy as np

from autopilot.guidance.trajectories import Reference
from auv.jit import as_kernel_array
from auv.vehicle.model import VehicleModel

from . import underactuated_kernel
from .base import ControlOutput
from .underactuated import DOF, UnderactuatedGains


@dataclass(frozen=True)
class BoundedShaping:
    alpha: float = 1.0          # share of the pitch / yaw moment authority for the potential
    beta: float = 0.8           # share of the yaw authority the Munk moment may take
    heave_share: float = 0.6    # share of the heave authority for the depth potential
    surge_share: float = 0.5    # share of the surge authority for the horizontal potential
    d_speed: float = 60.0       # N s/m, speed-governor damping above the speed cap
    d_rate: float = 60.0        # N m s, turn-rate governor damping above the turn-rate cap
    r_min: float = 0.05         # rad/s, the turn-rate cap never goes below this
    r_max: float = 0.5          # rad/s, nor above this
    u_min: float = 0.3          # m/s, the speed cap never goes below this
    u_max: float = 2.0          # m/s, nor above this

    def __post_init__(self) -> None:
        if self.d_speed < 0 or self.d_rate < 0:
            raise ValueError("d_speed and d_rate must be >= 0")
        if not 0.0 < self.r_min < self.r_max:
            raise ValueError("need 0 < r_min < r_max")
        for name in ("alpha", "beta", "heave_share", "surge_share"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {v}")
        if not 0.0 < self.u_min < self.u_max:
            raise ValueError("need 0 < u_min < u_max")


def axis_authority(B_T: np.ndarray, f_min: float, f_max: float) -> np.ndarray:
    """Largest generalised force (6,) each axis can get in both directions alone."""
    half = 0.5 * (f_max - f_min)
    return np.abs(B_T).sum(axis=1) * half


class BoundedUnderactuatedPCH:
    """eq 5.15 with a bounded-gradient potential sized by the thruster authority (module doc)."""

    def __init__(self, model: VehicleModel, gains: UnderactuatedGains,
                 shaping: BoundedShaping = BoundedShaping()) -> None:
        self.model = model
        self.k = gains
        self.s = shaping
        self.idx = [DOF[d] for d in gains.actuated]
        self.actuated = tuple(self.idx)
        self._mask = np.zeros(6)
        self._mask[self.idx] = 1.0
        self.D_a = np.diag(gains.D_a)
        thr = model.params.thrusters
        self.authority = axis_authority(thr.B_T, thr.f_min, thr.f_max)
        M = model.M
        self.munk = float(abs(M[1, 1] - M[0, 0]))           # kg, yaw row of C(nu) nu per u v
        self.m_u = float(M[0, 0])                            # kg, surge mass (turn sideslip)
        self.Y_vv = abs(float(model.params.D_derivs[1, 1]))  # kg/m, sway drag
        self.r_ok = shaping.r_max
        self._N_max = float(self.authority[5])
        self._set_bounds()
        self.u_ok = shaping.u_max

    def _set_bounds(self) -> None:
        """The potential's bounds k (gradient bound = q k) from the thruster authority."""
        s, q_p, q_a = self.s, self.k.q_pos, self.k.q_ang
        self.k_ang = np.array([np.inf, s.alpha * self.authority[4] / q_a,
                               s.alpha * self.authority[5] / q_a])
        self.k_z = float(s.heave_share * self.authority[2] / q_p)
        self.k_h = float(s.surge_share * self.authority[0] / q_p)
        self._k_theta, self._k_psi = float(self.k_ang[1]), float(self.k_ang[2])
        m = self.model
        self._kc = underactuated_kernel.constants(
            q_p, q_a, self.k_h, self.k_z, self._k_theta, self._k_psi, s.d_speed, s.d_rate, s.beta,
            self._N_max, self.munk, self.m_u, self.Y_vv, s.u_min, s.u_max, s.r_min, s.r_max, float(m.WB),
            m.rW, self.k.D_a, self._mask, m.M)

    def set_stiffness(self, q_pos: float, q_ang: float) -> None:
        """New q_pos, q_ang from the next step (MAVLink UPCH_Q_POS / UPCH_Q_ANG); the bounds
        on the gradients (forces) stay those of the thrusters."""
        self.k = replace(self.k, q_pos=float(q_pos), q_ang=float(q_ang))
        self._set_bounds()

    def _grad(self, e: list) -> tuple:
        """Bounded potential gradient on floats (NED position part, then the three angles)."""
        q_p, q_a = self.k.q_pos, self.k.q_ang
        k_h, k_z, k_t, k_p = self.k_h, self.k_z, self._k_theta, self._k_psi
        n = math.sqrt(e[0] * e[0] + e[1] * e[1])
        if n > 1e-9:
            c = q_p * k_h * tanh(n / k_h)
            g0, g1 = c * e[0] / n, c * e[1] / n
        else:
            g0 = g1 = 0.0
        return (g0, g1, q_p * k_z * tanh(e[2] / k_z), q_a * e[3],     # phi_t = 0 (phi_d = phi)
                q_a * k_t * tanh(e[4] / k_t), q_a * k_p * tanh(e[5] / k_p))

    def _potential(self, e: list) -> float:
        """sum q k^2 log cosh(e / k) on floats."""
        q_p, q_a = self.k.q_pos, self.k.q_ang
        k_h, k_z, k_t, k_p = self.k_h, self.k_z, self._k_theta, self._k_psi
        v = q_p * (k_h * k_h) * _logcosh(math.sqrt(e[0] * e[0] + e[1] * e[1]) / k_h) + q_p * (k_z * k_z) * _logcosh(e[2] / k_z)
        v += 0.5 * q_a * (e[3] * e[3])
        v += q_a * (k_t * k_t) * _logcosh(e[4] / k_t) + q_a * (k_p * k_p) * _logcosh(e[5] / k_p)
        return v

    def grad_V(self, eta_t: np.ndarray) -> np.ndarray:
        """Bounded potential gradient (NED position part, then the three angles)."""
        return np.array(self._grad(np.asarray(eta_t, dtype=float).tolist()))

    def V(self, eta_t: np.ndarray) -> float:
        """The bounded potential, sum q k^2 log cosh(e / k), at the current bounds."""
        return self._potential(np.asarray(eta_t, dtype=float).tolist())

    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, ref: Reference,
             dt: float) -> ControlOutput:
        """One step: one call of the compiled ``underactuated_kernel.bounded_step`` (eq 5.15 with the
        bounded potential, the governors, H_s)."""
        o = np.empty(9)
        underactuated_kernel.bounded_step(as_kernel_array(eta), as_kernel_array(nu), as_kernel_array(ref.eta),
                                          self._kc, o)
        H_s, u_ok, r_ok = o[6:].tolist()
        self.u_ok, self.r_ok = u_ok, r_ok
        return ControlOutput(tau=o[:6], H_s=H_s, eta_d=ref.eta, extra={"u_ok": u_ok, "r_ok": r_ok})

    def applied(self, tau: np.ndarray) -> None:
        """The law keeps no memory of the applied force."""


_LOG2 = math.log(2.0)


def _logcosh(x: float) -> float:
    """log cosh x without overflow."""
    a = abs(x)
    return a + math.log1p(math.exp(-2.0 * a)) - _LOG2
