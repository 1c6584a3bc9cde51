"""The guidance stage: from the trajectory (later: the mission) to the desired reference the
control law tracks.

``TrajectoryGuidance`` passes the trajectory through (fully actuated laws track its full pose).
``LOSGuidance`` replaces the attitude by the line-of-sight attitude of eqs 5.1-5.2 (with the
look-ahead guard of ``los.py``) and phi_d = phi, for the underactuated laws of chapter 5.
Both return ``(trajectory reference, desired reference)``: the first is what the vehicle is
scored against, the second what the law is given.
"""
from __future__ import annotations

import math
from typing import Callable, Protocol

import numpy as np

from .los import LineOfSight
from .trajectories import Reference

Trajectory = Callable[[float], Reference]


class Guidance(Protocol):
    trajectory: Trajectory

    def __call__(self, t: float, eta: np.ndarray) -> tuple[Reference, Reference]: ...


class TrajectoryGuidance:
    def __init__(self, trajectory: Trajectory) -> None:
        self.trajectory = trajectory

    def __call__(self, t: float, eta: np.ndarray) -> tuple[Reference, Reference]:
        ref = self.trajectory(t)
        return ref, ref


class Pacing:
    """Path clock for a vehicle that cannot keep up (used with the bounded law): the
    reference is evaluated at a path time tau that advances at a rate
        rho = clip(1 - (lag - d0) / d1, rho_min, rho_max)   (rho <= 1 while tau = t),
    where lag is how far (m) the vehicle is behind the reference along the path's direction
    of travel. On schedule it is the time-parametrised reference; once slipped, the clock
    runs faster (up to rho_max) while the vehicle is within d0 of the reference, so the slip
    is made up when the vehicle can, and the target never falls behind the vehicle (which
    would turn it round). A vehicle slowed by
    the current (or by the bounded law's speed governor) follows the same path later instead
    of cutting across it to catch up at a speed it cannot hold. ``slip`` = t - tau is the
    schedule slip, reported with the tracking error."""

    def __init__(self, d0: float = 2.0, d1: float = 4.0, rho_min: float = 0.1,
                 rho_max: float = 1.2) -> None:
        if not (d0 >= 0 and d1 > 0 and 0 < rho_min <= 1 <= rho_max):
            raise ValueError("pacing needs d0 >= 0 m, d1 > 0 m and 0 < rho_min <= 1 <= rho_max")
        self.d0, self.d1 = float(d0), float(d1)
        self.rho_min, self.rho_max = float(rho_min), float(rho_max)
        self.tau: float | None = None
        self._t: float | None = None
        self.rho = 1.0

    def __call__(self, t: float, p: np.ndarray, trajectory: Trajectory) -> Reference:
        t = float(t)
        if self.tau is None or self._t is None:
            self.tau, self._t = t, t
        dt = t - self._t
        if dt > 0:
            self.tau = min(t, self.tau + self.rho * dt)                # never ahead of real time
        self._t = t
        ref = trajectory(self.tau)
        r0, r1, r2 = ref.eta.tolist()[:3]
        v0, v1, v2 = ref.eta_dot.tolist()[:3]
        p0, p1, p2 = p.tolist()[:3]
        sp = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        lag = ((r0 - p0) * v0 + (r1 - p1) * v1 + (r2 - p2) * v2) / sp if sp > 1e-6 else 0.0
        self.rho = self.rate(lag)
        return ref

    def rate(self, lag: float, rho_max: float | None = None) -> float:
        """rho = clip(1 - (lag - d0) / d1, rho_min, rho_max) for a vehicle ``lag`` m behind its
        reference (a mission's carrot advances at rho x the leg speed, with rho_max = 1)."""
        hi = self.rho_max if rho_max is None else rho_max
        return min(hi, max(self.rho_min, 1.0 - (lag - self.d0) / self.d1))

    @property
    def slip(self) -> float:
        return 0.0 if self.tau is None or self._t is None else self._t - self.tau


class HeadingFilter:
    """First-order low-pass (time constant T) of the LOS angles (theta_d, psi_d), on the
    circle: an observer that corrects its position in steps at each beacon fix (the Lyapunov
    observer: up to 0.4 m per fix) turns every step into a step of psi_d of up to
    0.4 m / look-ahead; unfiltered, each saturates the 10 N m yaw actuator."""

    def __init__(self, T: float) -> None:
        if T < 0:
            raise ValueError("the heading filter needs T >= 0 s")
        self.T = float(T)
        self._x: tuple[float, float] | None = None
        self._t: float | None = None

    def __call__(self, t: float, angles: np.ndarray) -> np.ndarray:
        a = np.asarray(angles, dtype=float).tolist()
        return np.array(self.filter(t, a[0], a[1]))

    def filter(self, t: float, theta: float, psi: float) -> tuple[float, float]:
        """The filtered (theta_d, psi_d) at time t for the LOS angles (theta, psi), on floats."""
        if self._x is None or self._t is None or self.T == 0:
            self._x, self._t = (theta, psi), float(t)
            return self._x
        x0, x1 = self._x
        dt = float(t) - self._t
        self._t = float(t)
        pi, two_pi = math.pi, 2 * math.pi
        if dt > 0:
            k = 1.0 - math.exp(-dt / self.T)
            x0 = x0 + k * ((theta - x0 + pi) % two_pi - pi)
            x1 = x1 + k * ((psi - x1 + pi) % two_pi - pi)
        # keep psi within pi of the target (the LOS unwraps near the vehicle's yaw)
        self._x = (theta + ((x0 - theta + pi) % two_pi - pi), psi + ((x1 - psi + pi) % two_pi - pi))
        return self._x


class LOSGuidance:
    def __init__(self, trajectory: Trajectory, los: LineOfSight, pacing: Pacing | None = None,
                 heading_filter: HeadingFilter | None = None) -> None:
        self.spec = None          # the GuidanceSpec it was built from (missions reuse it)
        self.trajectory = trajectory
        self.los = los
        self.pacing = pacing
        self.heading_filter = heading_filter

    def __call__(self, t: float, eta: np.ndarray) -> tuple[Reference, Reference]:
        ref = self.trajectory(t) if self.pacing is None else self.pacing(t, eta, self.trajectory)
        e = eta.tolist()
        r = ref.eta.tolist()
        v = ref.eta_dot.tolist()
        theta_d, psi_d = self.los.angles(e[0], e[1], e[2], r[0], r[1], r[2], v[0], v[1], v[2], e[5])
        if self.heading_filter is not None:
            theta_d, psi_d = self.heading_filter.filter(t, theta_d, psi_d)
        eta_d = np.array([r[0], r[1], r[2], e[3], theta_d, psi_d])       # phi_d = phi (eq 5.1-5.2)
        return ref, Reference(eta_d, ref.eta_dot, ref.eta_ddot, ref.eta_dddot)
