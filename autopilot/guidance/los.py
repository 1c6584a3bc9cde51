"""Line-of-sight desired attitude, eqs 5.1-5.2, with atan2, unwrapping and a guard.

    psi_d   = atan2(dy, dx)                       (eq 5.1)
    theta_d = atan2(-dz, sqrt(dx^2 + dy^2))       (eq 5.2)
    phi_d   = phi (roll is not actuated)

with (dx, dy, dz) = p_d - p. When the vehicle is within ``min_distance`` of the target the
angles are undefined (the vehicle would spin and the commands spike): then the desired
attitude falls back to the reference's own direction of travel if it is moving, or holds the
last value. psi_d is unwrapped to stay within pi of the vehicle's yaw.
"""
from __future__ import annotations

import math

import numpy as np


class LineOfSight:
    def __init__(self, min_distance: float = 1.0, max_pitch: float = math.radians(60.0)) -> None:
        if min_distance <= 0:
            raise ValueError("LOS min_distance must be > 0 m")
        self.min_distance = float(min_distance)
        self.max_pitch = float(max_pitch)
        self._last: tuple[float, float] | None = None
        self.n_guarded = 0

    def reset(self) -> None:
        self._last = None
        self.n_guarded = 0

    def __call__(self, p: np.ndarray, p_d: np.ndarray, p_d_dot: np.ndarray,
                 psi_now: float) -> tuple[float, float]:
        """Desired (theta_d, psi_d) pointing from p towards p_d."""
        dx, dy, dz = (p_d - p)[:3]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if dist >= self.min_distance:
            psi = math.atan2(dy, dx)
            theta = math.atan2(-dz, math.hypot(dx, dy))
        else:
            self.n_guarded += 1
            vx, vy, vz = p_d_dot[:3]
            if math.hypot(vx, vy) > 1e-3:
                psi = math.atan2(vy, vx)
                theta = math.atan2(-vz, math.hypot(vx, vy))
            elif self._last is not None:
                theta, psi = self._last
            else:
                theta, psi = 0.0, psi_now
        theta = max(-self.max_pitch, min(self.max_pitch, theta))
        psi = psi_now + math.remainder(psi - psi_now, 2 * math.pi)   # unwrap near the vehicle
        self._last = (theta, psi)
        return theta, psi
