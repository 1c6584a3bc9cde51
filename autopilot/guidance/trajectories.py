"""Reference trajectories used by the thesis: a horizontal circle with a surge-speed ramp
0 -> max -> 0, a descending helix, and waypoint lists.

Each gives ``Reference(eta, eta_dot, eta_ddot, eta_dddot)`` at any time t; the smooth ones are
C^3 (the backstepping baseline of section 3.4 needs the third derivative). The speed ramps use
the quintic smoothstep 6s^5 - 15s^4 + 10s^3, whose first two derivatives vanish at both ends,
so the speed is C^2 and the position C^3.
"""
from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np


class Reference:
    """The reference at one time: a plain class with slots (one or two are made per control
    tick). Treat it as a value: nothing mutates a Reference or its arrays once made."""

    __slots__ = ("eta", "eta_dot", "eta_ddot", "eta_dddot")

    def __init__(self, eta: np.ndarray, eta_dot: np.ndarray, eta_ddot: np.ndarray,
                 eta_dddot: np.ndarray) -> None:
        self.eta = eta               # (6,) desired position (NED, m) and Euler angles (rad)
        self.eta_dot = eta_dot       # (6,)
        self.eta_ddot = eta_ddot     # (6,)
        self.eta_dddot = eta_dddot   # (6,)

    def __repr__(self) -> str:
        return (f"Reference(eta={self.eta!r}, eta_dot={self.eta_dot!r}, eta_ddot={self.eta_ddot!r}, "
                f"eta_dddot={self.eta_dddot!r})")


class SpeedProfile:
    """Speed along the path: ramp up over t_ramp, hold v_max, ramp down over the last t_ramp.

    Returns (s, v, a, j): arc length, speed, its first and second derivatives.
    """

    def __init__(self, v_max: float, t_ramp: float, duration: float) -> None:
        if v_max < 0 or t_ramp <= 0 or duration < 2 * t_ramp:
            raise ValueError("speed profile needs v_max >= 0, t_ramp > 0 and duration >= 2 t_ramp")
        self.v_max, self.T, self.D = float(v_max), float(t_ramp), float(duration)
        # arc length gained by one ramp: v_max * T * int_0^1 smoothstep = v_max * T / 2
        self._s_ramp = 0.5 * v_max * t_ramp

    @staticmethod
    def _ramp(x: float) -> tuple[float, float, float, float]:
        """Smoothstep and its integral and derivatives, x in [0, 1]."""
        S = x ** 3 * (10 - 15 * x + 6 * x * x)
        iS = x ** 4 * (2.5 - 3 * x + x * x)            # integral of S from 0
        dS = 30 * x * x * (1 - x) ** 2
        d2S = 60 * x * (1 - x) * (1 - 2 * x)
        return iS, S, dS, d2S

    def __call__(self, t: float) -> tuple[float, float, float, float]:
        v, T, D = self.v_max, self.T, self.D
        if t <= 0:
            return 0.0, 0.0, 0.0, 0.0
        if t < T:
            iS, S, dS, d2S = self._ramp(t / T)
            return v * T * iS, v * S, v * dS / T, v * d2S / T ** 2
        s_hold_end = self._s_ramp + v * (D - 2 * T)
        if t <= D - T:
            return self._s_ramp + v * (t - T), v, 0.0, 0.0
        if t < D:
            x = (t - (D - T)) / T                     # ramp down: speed = v (1 - S(x))
            iS, S, dS, d2S = self._ramp(x)
            return s_hold_end + v * T * (x - iS), v * (1 - S), -v * dS / T, -v * d2S / T ** 2
        return 2 * self._s_ramp + v * (D - 2 * T), 0.0, 0.0, 0.0


class Helix:
    """Circle of radius R about (cx, cy) (counter-clockwise seen from above, i.e. towards +east
    from north) with depth z = z0 + slope * s; slope = 0 gives the horizontal circle.

    Desired attitude: roll 0, yaw along the tangent, pitch = -atan(slope) (nose down when
    descending). Derivatives are exact (chain rule on the speed profile).
    """

    def __init__(self, center: tuple[float, float], radius: float, z0: float, slope: float,
                 speed: SpeedProfile, phase: float = 0.0, z_max: float | None = None) -> None:
        if radius <= 0:
            raise ValueError("helix radius must be > 0 m")
        self.cx, self.cy = map(float, center)
        self.R, self.z0, self.slope, self.speed = float(radius), float(z0), float(slope), speed
        self.phase = float(phase)
        self.z_max = z_max
        self._k = 1.0 / math.sqrt(1.0 + self.slope ** 2)      # horizontal share of the path speed
        self._theta = -math.atan(self.slope)

    def __call__(self, t: float) -> Reference:
        s, v, a, j = self.speed(t)
        R = self.R
        # horizontal arc length s_h: the path speed v splits into horizontal and vertical parts
        k = self._k
        sh, vh, ah, jh = s * k, v * k, a * k, j * k
        z, zd, zdd, zddd = self.z0 + self.slope * sh, self.slope * vh, self.slope * ah, self.slope * jh
        if self.z_max is not None and z >= self.z_max:   # reached the bottom: stay there
            z, zd, zdd, zddd = self.z_max, 0.0, 0.0, 0.0
        ang = self.phase + sh / R
        w, wd, wdd = vh / R, ah / R, jh / R                # angle rate and its derivatives
        c, sn = math.cos(ang), math.sin(ang)
        x, y = self.cx + R * c, self.cy + R * sn
        xd, yd = -R * sn * w, R * c * w
        xdd = -R * c * w * w - R * sn * wd
        ydd = -R * sn * w * w + R * c * wd
        xddd = R * sn * w ** 3 - 3 * R * c * w * wd - R * sn * wdd
        yddd = -R * c * w ** 3 - 3 * R * sn * w * wd + R * c * wdd
        psi = ang + math.pi / 2
        theta = self._theta if zd != 0.0 or self.z_max is None else 0.0
        eta = np.array([x, y, z, 0.0, theta, psi])
        return Reference(eta,
                         np.array([xd, yd, zd, 0.0, 0.0, w]),
                         np.array([xdd, ydd, zdd, 0.0, 0.0, wd]),
                         np.array([xddd, yddd, zddd, 0.0, 0.0, wdd]))


class Waypoints:
    """Straight segments between waypoints at constant speed (position C^0, velocity jumps).

    Desired yaw along the segment, pitch from its slope; derivatives are zero past the last point.
    """

    def __init__(self, points: np.ndarray, speed: float) -> None:
        P = np.asarray(points, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or len(P) < 2:
            raise ValueError("waypoints need at least two [x, y, z] points")
        if speed <= 0:
            raise ValueError("waypoint speed must be > 0 m/s")
        seg = np.diff(P, axis=0)
        L = np.linalg.norm(seg, axis=1)
        if np.any(L < 1e-9):
            raise ValueError("consecutive waypoints must differ")
        self.P, self.seg, self.L, self.speed = P, seg, L, float(speed)
        self.s_cum = np.concatenate([[0.0], np.cumsum(L)])
        # per segment, made once: start, unit direction, yaw and pitch along it
        self._cum = self.s_cum.tolist()
        self._legs = []
        for i in range(len(L)):
            d = (seg[i] / L[i]).tolist()
            self._legs.append((tuple(P[i].tolist()), d, math.atan2(d[1], d[0]),
                               -math.atan2(d[2], math.hypot(d[0], d[1]))))

    def __call__(self, t: float) -> Reference:
        cum = self._cum
        s = min(max(t, 0.0) * self.speed, cum[-1])
        i = min(bisect_right(cum, s) - 1, len(self._legs) - 1)     # np.searchsorted(side="right")
        p0, d, psi, theta = self._legs[i]
        a = s - cum[i]
        eta = np.array([p0[0] + d[0] * a, p0[1] + d[1] * a, p0[2] + d[2] * a, 0.0, theta, psi])
        v = self.speed
        vel = (np.array([d[0] * v, d[1] * v, d[2] * v, 0.0, 0.0, 0.0]) if s < cum[-1] else np.zeros(6))
        return Reference(eta, vel, np.zeros(6), np.zeros(6))
