"""Message types shared by the plant, the sensors, the autopilot and (later) the buses.

Every sensor sample carries the time it was measured (``t_meas``) and the time it becomes
available to the autopilot (``t_avail`` = t_meas + latency). Times are simulation seconds.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class InsSample:
    t_meas: float
    t_avail: float
    euler: np.ndarray        # rad, (phi, theta, psi)
    omega: np.ndarray        # rad/s, body rates (p, q, r)
    velocity: np.ndarray     # m/s, body linear velocity (u, v, w)
    position_dr: np.ndarray  # m, NED dead-reckoned position (drifts)
    kind: str = "ins"


@dataclass(frozen=True)
class DepthSample:
    t_meas: float
    t_avail: float
    depth: float             # m, positive down
    kind: str = "depth"


@dataclass(frozen=True)
class BeaconFix:
    t_meas: float            # time the vehicle was at `position`
    t_avail: float           # time the fix reaches the vehicle (acoustic travel + processing)
    position: np.ndarray     # m, NED
    sigma: float             # m, the sensor's stated 1-sigma (range-dependent)
    kind: str = "beacon"


SensorSample = InsSample | DepthSample | BeaconFix


@dataclass(frozen=True)
class ThrusterCommand:
    t: float
    forces: np.ndarray       # N, one per thruster (or 6 generalised forces for the ideal actuator)


@dataclass(frozen=True)
class PlantState:
    """Ground truth of the plant at time t (for sensors, scoring and logs only)."""

    t: float
    position: np.ndarray     # m, NED
    quaternion: np.ndarray   # body -> NED, scalar first
    euler: np.ndarray        # rad, (phi, theta, psi) derived from the quaternion
    nu: np.ndarray           # body velocities (u, v, w, p, q, r)
    thrust: np.ndarray       # N, actual thruster forces (empty for the ideal actuator)
    tau: np.ndarray          # generalised actuator force applied (6)
    b: np.ndarray            # current bias (6)

    @property
    def eta(self) -> np.ndarray:
        return np.concatenate([self.position, self.euler])
