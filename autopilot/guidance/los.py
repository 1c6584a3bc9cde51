"""Line-of-sight desired attitude, eqs 5.1-5.2, with atan2, unwrapping and a guard.

    psi_d   = atan2(dy, dx)                       (eq 5.1)
    theta_d = atan2(-dz, sqrt(dx^2 + dy^2))       (eq 5.2)
    phi_d   = phi (roll is not actuated)

The thesis aims at the reference point itself, (dx, dy, dz) = p_d - p. Those angles are
undefined when the vehicle reaches the point, and swing by up to 180 deg as it passes it (the
vehicle spins, the commands spike). Guard: aim at a point ``look_ahead`` metres ahead of the
reference along its direction of travel, (dx, dy, dz) = p_d + L v_d/|v_d| - p; when even that
is closer than ``min_distance`` (a stationary reference reached) hold the last angles. With
look_ahead = 0 this is eq 5.1-5.2 as printed plus the hold. psi_d is unwrapped to stay within
pi of the vehicle's yaw, so the error fed to the controller never jumps by 2 pi.
"""
from __future__ import annotations

import math

import numpy as np


class LineOfSight:
    def __init__(self, look_ahead: float = 3.0, min_distance: float = 0.5,
                 max_pitch: float = math.radians(60.0)) -> None:
        if look_ahead < 0 or min_distance <= 0:
            raise ValueError("LOS needs look_ahead >= 0 m and min_distance > 0 m")
        self.look_ahead = float(look_ahead)
        self.min_distance = float(min_distance)
        self.max_pitch = float(max_pitch)
        self._last: tuple[float, float] | None = None
        self.n_guarded = 0

    def __call__(self, p: np.ndarray, p_d: np.ndarray, p_d_dot: np.ndarray,
                 psi_now: float) -> tuple[float, float]:
        """Desired (theta_d, psi_d) pointing from p towards the (look-ahead) target."""
        x, y, z = np.asarray(p[:3], dtype=float).tolist()
        xd, yd, zd = np.asarray(p_d[:3], dtype=float).tolist()
        vx, vy, vz = np.asarray(p_d_dot[:3], dtype=float).tolist()
        return self.angles(x, y, z, xd, yd, zd, vx, vy, vz, float(psi_now))

    def angles(self, x: float, y: float, z: float, xd: float, yd: float, zd: float,
               vx: float, vy: float, vz: float, psi_now: float) -> tuple[float, float]:
        """``__call__`` on floats: vehicle at (x, y, z), reference at (xd, yd, zd) moving at
        (vx, vy, vz)."""
        dx, dy, dz = xd - x, yd - y, zd - z
        speed = math.sqrt(vx ** 2 + vy ** 2 + vz ** 2)
        L = self.look_ahead
        if L > 0 and speed > 1e-6:
            dx, dy, dz = dx + L * vx / speed, dy + L * vy / speed, dz + L * vz / speed
        if math.sqrt(dx * dx + dy * dy + dz * dz) >= self.min_distance:
            psi = math.atan2(dy, dx)
            theta = math.atan2(-dz, math.hypot(dx, dy))
        else:
            self.n_guarded += 1
            theta, psi = self._last if self._last is not None else (0.0, psi_now)
        theta = max(-self.max_pitch, min(self.max_pitch, theta))
        psi = psi_now + math.remainder(psi - psi_now, 2 * math.pi)   # unwrap near the vehicle
        self._last = (theta, psi)
        return theta, psi
