"""Mission guidance: waypoint legs for the underactuated laws, and station keeping.

``MissionGuidance`` follows straight legs between NED waypoints. A reference point (the
"carrot") moves along the current leg at the leg's speed, never behind the vehicle's
projection on the leg and never more than ``lead_max`` ahead of it, so a vehicle held back by
current or saturation is not left behind by its own reference, and one ahead of it is not
turned round. The desired attitude is the LOS
attitude of eqs 5.1-5.2 towards the carrot (``los.py``, with its look-ahead). A waypoint is
reached when the carrot is at its end and the vehicle is within ``accept_radius`` or has
passed the plane through the waypoint normal to the leg (so a vehicle that misses the
circle by a little does not turn back); a loiter item must be reached within the radius and
then holds there for its time. After the last item the guidance holds station.

The carrot and the attitude use the trajectory's guidance spec (``factory.GuidanceSpec``):
with the bounded law, the carrot advances at rho x the leg speed, rho from the same path
clock as a time-parametrised path (``Pacing.rate``, capped at 1: a mission has no schedule
to make up), and the LOS angles pass through the same filter.

A leg whose horizontal length is under ``r_vertical`` (a dive from the surface to the first
item, an ascent) is flown as station keeping at its end point (``HoldGuidance``): LOS along
a near-vertical leg would aim at a point almost straight below and swing the heading.
A ``surface`` leg (return to launch, and the end of a mission without one) goes to its
point at depth, then rises to the surface there, and holds at the surface; it is reached
when the vehicle is within ``surface_depth`` of the surface.

``HoldGuidance`` keeps station at a point without the LOS flip: an underactuated vehicle
cannot hold a point with LOS aimed at it (the desired yaw swings by 180 deg as it passes).
Outside ``r_out`` it turns towards the point (LOS); inside ``r_in`` it freezes the desired
yaw and lets surge and heave close the along-track and depth errors; between the two radii
it keeps what it was doing (hysteresis).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .guidance import HeadingFilter, Pacing
from .los import LineOfSight
from .trajectories import Reference

_Z6 = np.zeros(6)


@dataclass(frozen=True)
class Leg:
    target: np.ndarray       # (3,) NED m
    speed: float             # m/s along the leg
    loiter_s: float = 0.0    # s to hold at the target once reached
    seq: int = 0             # mission item this leg comes from
    surface: bool = False    # rise to the surface at the target, then hold there


class HoldGuidance:
    def __init__(self, point: np.ndarray, r_in: float = 2.0, r_out: float = 5.0) -> None:
        if not 0 < r_in < r_out:
            raise ValueError("station keeping needs 0 < r_in < r_out")
        self.point = np.array(point, dtype=float)
        self._pt = tuple(self.point.tolist())
        self.r_in, self.r_out = float(r_in), float(r_out)
        self._psi_hold: float | None = None

    def trajectory(self, t: float) -> Reference:
        return Reference(np.array([*self._pt, 0.0, 0.0, 0.0]), _Z6, _Z6, _Z6)

    def __call__(self, t: float, eta: np.ndarray) -> tuple[Reference, Reference]:
        ref = self.trajectory(t)
        e = eta.tolist()
        px, py, pz = self._pt
        d0, d1 = px - e[0], py - e[1]
        dist = math.hypot(d0, d1)
        if dist > self.r_out or (self._psi_hold is None and dist > self.r_in):
            self._psi_hold = None
            psi_d = math.atan2(d1, d0)                                 # approach (LOS, eq 5.1)
        else:
            if self._psi_hold is None:
                self._psi_hold = e[5]                                  # freeze the heading
            psi_d = self._psi_hold
        psi_d = e[5] + math.remainder(psi_d - e[5], 2 * math.pi)
        eta_d = np.array([px, py, pz, e[3], 0.0, psi_d])
        return ref, Reference(eta_d, _Z6, _Z6, _Z6)


class MissionGuidance:
    def __init__(self, legs: list[Leg], start: np.ndarray, los: LineOfSight,
                 accept_radius: float = 2.0, lead_max: float = 6.0,
                 max_pitch: float = math.radians(30.0), pacing: Pacing | None = None,
                 heading_filter: HeadingFilter | None = None, r_vertical: float = 5.0,
                 surface_depth: float = 0.3) -> None:
        if not legs:
            raise ValueError("a mission needs at least one leg")
        self.legs = legs
        self.los = los
        self._pace = pacing
        self.heading_filter = heading_filter
        self.r_vertical = float(r_vertical)
        self.surface_depth = float(surface_depth)
        self._surfacing: HoldGuidance | None = None
        self._vhold: tuple[int, HoldGuidance] | None = None
        self.look_ahead = los.look_ahead
        self._aim = LineOfSight(0.0, los.min_distance, min(los.max_pitch, max_pitch))   # eq 5.1-5.2
        self.accept_radius = float(accept_radius)
        self.lead_max = float(lead_max)
        self.i = 0
        self._p0 = np.array(start, dtype=float)
        self._s = 0.0
        self._t: float | None = None
        self._loiter_until: float | None = None
        self.reached_seq = -1
        self.hold: HoldGuidance | None = None
        self._loiter: HoldGuidance | None = None
        self._geom: tuple | None = None      # the current leg's geometry (see _leg)
        # the legs' own segments (leg j from leg j-1's target), for the look-ahead
        self._segs = [None] + [self._segment(legs[j - 1].target, legs[j].target) for j in range(1, len(legs))]

    @staticmethod
    def _segment(a: np.ndarray, b: np.ndarray) -> tuple:
        """(b - a, |b - a|) as floats."""
        seg = b - a
        return tuple(seg.tolist()), float(np.linalg.norm(seg))

    def _leg(self) -> tuple:
        """Geometry of the current leg from _p0, made once per leg: (d, L, seg, psi, theta,
        vertical) with d the unit direction ([1, 0, 0] for a zero-length leg)."""
        g = self._geom
        if g is None or g[0] != self.i:
            leg = self.legs[self.i]
            d, L = self._dir(leg)
            psi = math.atan2(d[1], d[0])
            theta = -math.atan2(d[2], math.hypot(d[0], d[1]))
            seg, _ = self._segment(self._p0, leg.target)
            g = self._geom = (self.i, tuple(d.tolist()), L, seg, psi, theta, self._vertical(leg),
                              tuple(self._p0.tolist()), tuple(leg.target.tolist()))
        return g

    @property
    def complete(self) -> bool:
        return self.hold is not None

    @property
    def current_seq(self) -> int:
        return self.legs[min(self.i, len(self.legs) - 1)].seq

    def trajectory(self, t: float) -> Reference:
        if self.hold is not None:
            return self.hold.trajectory(t)
        _, d, L, _, psi, theta, _, p0, _ = self._leg()
        speed = self.legs[self.i].speed
        m = min(self._s, L)
        eta = np.array([p0[0] + d[0] * m, p0[1] + d[1] * m, p0[2] + d[2] * m, 0.0, theta, psi])
        vel = (np.array([d[0] * speed, d[1] * speed, d[2] * speed, 0.0, 0.0, 0.0]) if self._s < L else _Z6)
        return Reference(eta, vel, _Z6, _Z6)

    def _dir(self, leg: Leg) -> tuple[np.ndarray, float]:
        seg = leg.target - self._p0
        L = float(np.linalg.norm(seg))
        return (seg / L if L > 1e-9 else np.array([1.0, 0.0, 0.0])), L

    def _advance(self, t: float, eta: np.ndarray) -> None:
        leg = self.legs[self.i]
        _, d, L, _, _, _, vertical, p0, target = self._leg()
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        self._t = t
        x, y, z = eta.tolist()[:3]
        along = d[0] * (x - p0[0]) + d[1] * (y - p0[1]) + d[2] * (z - p0[2])   # vehicle's projection
        # the carrot moves at the leg speed (x the path clock's rate), never behind the
        # vehicle's projection (LOS would turn it round), never more than lead_max ahead of it
        rho = 1.0 if self._pace is None else self._pace.rate(self._s - along, 1.0)
        self._s = min(max(self._s + rho * leg.speed * dt, along), max(along, 0.0) + self.lead_max, L)
        if self._surfacing is not None:                              # rising at the target
            if z > self.surface_depth:
                return
            self._surfacing = None
            self._next(leg, surfaced=True)
            return
        at_end = self._s >= L - 1e-9
        dx, dy, dz = x - target[0], y - target[1], z - target[2]
        near = math.sqrt(dx * dx + dy * dy + dz * dz) <= self.accept_radius
        passed = along >= L and self._loiter is None and leg.loiter_s <= 0 and not vertical
        if not (at_end and (near or passed)):       # passed: beyond the plane through the
            return                                   # waypoint normal to the leg (no loop back)
        if leg.surface:
            self._surfacing = HoldGuidance(np.array([leg.target[0], leg.target[1], 0.0]))
            return
        if leg.loiter_s > 0:
            if self._loiter_until is None:
                self._loiter_until = t + leg.loiter_s
                self._loiter = HoldGuidance(leg.target)
            if t < self._loiter_until:
                return
        self._next(leg)

    def _next(self, leg: Leg, surfaced: bool = False) -> None:
        self.reached_seq = max(self.reached_seq, leg.seq)
        self._loiter_until = None
        self._loiter = None
        self._p0 = leg.target.copy()
        if surfaced:
            self._p0[2] = 0.0
        self._s = 0.0
        self.i += 1
        self._geom = None
        if self.i >= len(self.legs):
            self.hold = HoldGuidance(self._p0)

    def _vertical(self, leg: Leg) -> bool:
        return float(np.hypot(*(leg.target[:2] - self._p0[:2]))) < self.r_vertical

    def __call__(self, t: float, eta: np.ndarray) -> tuple[Reference, Reference]:
        if self.hold is None:
            self._advance(t, eta)
        if self.hold is not None:
            return self.hold(t, eta)
        if self._loiter is not None:                                 # loitering: keep station
            return self._loiter(t, eta)
        if self._surfacing is not None:                              # rising at the target
            return self._surfacing(t, eta)
        if self._leg()[6]:                                           # dive / ascent in place
            if self._vhold is None or self._vhold[0] != self.i:
                self._vhold = (self.i, HoldGuidance(self.legs[self.i].target))
            return self._vhold[1](t, eta)
        ref = self.trajectory(t)
        ax, ay, az = self._along(self.look_ahead)
        e = eta.tolist()
        theta_d, psi_d = self._aim.angles(e[0], e[1], e[2], ax, ay, az, 0.0, 0.0, 0.0, e[5])
        if self.heading_filter is not None:
            theta_d, psi_d = self.heading_filter.filter(t, theta_d, psi_d)
        r = ref.eta.tolist()
        eta_d = np.array([r[0], r[1], r[2], e[3], theta_d, psi_d])
        return ref, Reference(eta_d, ref.eta_dot, ref.eta_ddot, ref.eta_dddot)

    def _along(self, dist: float) -> tuple[float, float, float]:
        """``_along_path`` on floats, with the legs' geometry made once."""
        _, _, L, seg, _, _, _, p0, _ = self._leg()
        i, s = self.i, self._s
        n = len(self.legs)
        while True:
            leg = self.legs[i]
            if s + dist <= L or i + 1 >= n or leg.loiter_s > 0:
                d = (seg[0] / L, seg[1] / L, seg[2] / L) if L > 1e-9 else (0.0, 0.0, 0.0)
                if i + 1 < n or s + dist <= L:
                    m = min(s + dist, L)
                    return p0[0] + d[0] * m, p0[1] + d[1] * m, p0[2] + d[2] * m
                tx, ty, tz = leg.target.tolist()
                m = s + dist - L
                return tx + d[0] * m, ty + d[1] * m, tz + d[2] * m
            dist -= max(L - s, 0.0)
            p0, i, s = tuple(leg.target.tolist()), i + 1, 0.0
            seg, L = self._segs[i]

