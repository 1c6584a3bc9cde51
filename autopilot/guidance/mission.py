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
        self.r_in, self.r_out = float(r_in), float(r_out)
        self._psi_hold: float | None = None

    def trajectory(self, t: float) -> Reference:
        return Reference(np.concatenate([self.point, [0.0, 0.0, 0.0]]), _Z6, _Z6, _Z6)

    def __call__(self, t: float, eta: np.ndarray) -> tuple[Reference, Reference]:
        ref = self.trajectory(t)
        d = self.point[:2] - eta[:2]
        dist = math.hypot(d[0], d[1])
        if dist > self.r_out or (self._psi_hold is None and dist > self.r_in):
            self._psi_hold = None
            psi_d = math.atan2(d[1], d[0])                            # approach (LOS, eq 5.1)
        else:
            if self._psi_hold is None:
                self._psi_hold = float(eta[5])                         # freeze the heading
            psi_d = self._psi_hold
        psi_d = eta[5] + math.remainder(psi_d - eta[5], 2 * math.pi)
        eta_d = np.array([*self.point, eta[3], 0.0, psi_d])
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

    @property
    def complete(self) -> bool:
        return self.hold is not None

    @property
    def current_seq(self) -> int:
        return self.legs[min(self.i, len(self.legs) - 1)].seq

    def trajectory(self, t: float) -> Reference:
        if self.hold is not None:
            return self.hold.trajectory(t)
        leg = self.legs[self.i]
        d, L = self._dir(leg)
        p = self._p0 + d * min(self._s, L)
        moving = self._s < L
        vel = np.concatenate([d * leg.speed, np.zeros(3)]) if moving else _Z6
        psi = math.atan2(d[1], d[0])
        theta = -math.atan2(d[2], math.hypot(d[0], d[1]))
        return Reference(np.concatenate([p, [0.0, theta, psi]]), vel, _Z6, _Z6)

    def _dir(self, leg: Leg) -> tuple[np.ndarray, float]:
        seg = leg.target - self._p0
        L = float(np.linalg.norm(seg))
        return (seg / L if L > 1e-9 else np.array([1.0, 0.0, 0.0])), L

    def _advance(self, t: float, eta: np.ndarray) -> None:
        leg = self.legs[self.i]
        d, L = self._dir(leg)
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        self._t = t
        along = float(d @ (eta[:3] - self._p0))                      # vehicle's projection
        # the carrot moves at the leg speed (x the path clock's rate), never behind the
        # vehicle's projection (LOS would turn it round), never more than lead_max ahead of it
        rho = 1.0 if self._pace is None else self._pace.rate(self._s - along, 1.0)
        self._s = min(max(self._s + rho * leg.speed * dt, along), max(along, 0.0) + self.lead_max, L)
        if self._surfacing is not None:                              # rising at the target
            if eta[2] > self.surface_depth:
                return
            self._surfacing = None
            self._next(leg, surfaced=True)
            return
        at_end = self._s >= L - 1e-9
        near = np.linalg.norm(eta[:3] - leg.target) <= self.accept_radius
        passed = along >= L and self._loiter is None and leg.loiter_s <= 0 and not self._vertical(leg)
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
        leg = self.legs[self.i]
        if self._vertical(leg):                                      # dive / ascent in place
            if self._vhold is None or self._vhold[0] != self.i:
                self._vhold = (self.i, HoldGuidance(leg.target))
            return self._vhold[1](t, eta)
        ref = self.trajectory(t)
        aim = self._along_path(self.look_ahead)
        theta_d, psi_d = self._aim(eta[:3], aim, _Z6[:3], eta[5])
        if self.heading_filter is not None:
            theta_d, psi_d = self.heading_filter(t, np.array([theta_d, psi_d]))
        eta_d = np.array([*ref.eta[:3], eta[3], theta_d, psi_d])
        return ref, Reference(eta_d, ref.eta_dot, ref.eta_ddot, ref.eta_dddot)

    def _along_path(self, dist: float) -> np.ndarray:
        """The point ``dist`` m ahead of the carrot along the remaining legs: the LOS look-ahead
        follows the path round a corner instead of overshooting it (no heading step at a
        waypoint)."""
        p0, i, s = self._p0, self.i, self._s
        while True:
            leg = self.legs[i]
            seg = leg.target - p0
            L = float(np.linalg.norm(seg))
            if s + dist <= L or i + 1 >= len(self.legs) or leg.loiter_s > 0:
                d = seg / L if L > 1e-9 else np.zeros(3)
                return p0 + d * min(s + dist, L) if i + 1 < len(self.legs) or s + dist <= L \
                    else leg.target + d * (s + dist - L)
            dist -= max(L - s, 0.0)
            p0, i, s = leg.target, i + 1, 0.0
