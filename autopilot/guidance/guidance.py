"""The guidance stage: from the trajectory (later: the mission) to the desired reference the
control law tracks.

``TrajectoryGuidance`` passes the trajectory through (fully actuated laws track its full pose).
``LOSGuidance`` replaces the attitude by the line-of-sight attitude of eqs 5.1-5.2 (with the
look-ahead guard of ``los.py``) and phi_d = phi, for the underactuated laws of chapter 5.
Both return ``(trajectory reference, desired reference)``: the first is what the vehicle is
scored against, the second what the law is given.
"""
from __future__ import annotations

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


class LOSGuidance:
    def __init__(self, trajectory: Trajectory, los: LineOfSight) -> None:
        self.trajectory = trajectory
        self.los = los

    def __call__(self, t: float, eta: np.ndarray) -> tuple[Reference, Reference]:
        ref = self.trajectory(t)
        theta_d, psi_d = self.los(eta[:3], ref.eta[:3], ref.eta_dot[:3], eta[5])
        eta_d = np.array([*ref.eta[:3], eta[3], theta_d, psi_d])        # phi_d = phi (eq 5.1-5.2)
        return ref, Reference(eta_d, ref.eta_dot, ref.eta_ddot, ref.eta_dddot)
