"""Build a reference trajectory from a scenario's ``reference`` section.

The keys each type takes are the tuples below, next to the code that reads them (the
trajectory of a scripted mission takes the same keys, ground/missions/scripted.py).
"""
from __future__ import annotations

import numpy as np

from vehicle.config import Section

from .guidance import Guidance, HeadingFilter, LOSGuidance, Pacing, TrajectoryGuidance, Trajectory
from .los import LineOfSight
from .trajectories import Helix, SpeedProfile, Waypoints

TYPES = ("circle", "helix", "waypoints")
PATH_KEYS = ("type", "center", "radius", "v_max", "t_ramp", "path_duration", "phase_deg")
KEYS: dict[str, tuple[str, ...]] = {
    "circle": PATH_KEYS + ("depth",),
    "helix": PATH_KEYS + ("z0", "slope", "z_max"),
    "waypoints": ("type", "points", "speed"),
}
LOS_KEYS = ("los_look_ahead", "los_min_distance")   # in the controller section (build_guidance)


def build_reference(sec: Section, duration: float):
    kind = sec.string("type", choices=TYPES)
    sec.check_keys(KEYS[kind], f" for a {kind}")
    if kind == "waypoints":
        pts = sec.raw("points")
        if not isinstance(pts, list) or len(pts) < 2:
            raise sec.error("points", "expected a list of at least two [x, y, z] points (m)")
        P = np.array([Section({f"points[{i}]": p}, sec.source, sec.path).vector(f"points[{i}]", 3, "m")
                      for i, p in enumerate(pts)])
        try:
            return Waypoints(P, sec.number("speed", "m/s", positive=True))
        except ValueError as exc:
            raise sec.error("points", str(exc)) from None
    center = sec.vector("center", 2, "m", default=[0.0, 0.0])
    radius = sec.number("radius", "m", positive=True)
    v_max = sec.number("v_max", "m/s", nonneg=True)
    t_ramp = sec.number("t_ramp", "s", positive=True)
    path_duration = sec.number("path_duration", "s", default=duration, positive=True)
    if path_duration < 2 * t_ramp:
        raise sec.error("t_ramp", f"the ramps (2 x {t_ramp:g} s) do not fit in {path_duration:g} s")
    speed = SpeedProfile(v_max, t_ramp, path_duration)
    phase = np.radians(sec.number("phase_deg", "deg", default=0.0))
    if kind == "circle":
        return Helix(center, radius, sec.number("depth", "m"), 0.0, speed, phase)
    z_max = sec.number("z_max", "m", default=1e9)
    return Helix(center, radius, sec.number("z0", "m"), sec.number("slope", "m/m"), speed, phase,
                 z_max=z_max)


PACING_KEYS = ("d0", "d1", "rho_min", "rho_max", "heading_T")   # controller.pacing, the bounded law's path clock


def build_guidance(controller: Section, trajectory: Trajectory) -> Guidance:
    """LOS attitude for the underactuated laws of chapter 5 (its guard parameters live in the
    controller section: ``los_look_ahead``, ``los_min_distance``); the trajectory otherwise."""
    if controller.string("type") != "underactuated_pch":
        return TrajectoryGuidance(trajectory)
    los = LineOfSight(controller.number("los_look_ahead", "m", default=3.0, nonneg=True),
                      controller.number("los_min_distance", "m", default=0.5, positive=True))
    pacing = heading = None
    if controller.string("form", default="thesis") == "bounded":   # the bounded law's path clock
        pc = controller.section("pacing", default={}).check_keys(PACING_KEYS)
        pacing = Pacing(pc.number("d0", "m", default=2.0, nonneg=True),
                        pc.number("d1", "m", default=4.0, positive=True),
                        pc.number("rho_min", default=0.1, positive=True, hi=1.0),
                        pc.number("rho_max", default=1.2, lo=1.0))
        heading = HeadingFilter(pc.number("heading_T", "s", default=1.0, nonneg=True))
    return LOSGuidance(trajectory, los, pacing, heading)
