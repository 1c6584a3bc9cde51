"""Message types shared by the plant, the sensors, the autopilot and the buses.

Every message carries a measurement (or command) time ``t`` / ``t_meas`` in simulation
seconds, a sequence number ``seq`` (per sender and topic) and the vehicle id. Arrays are
copied and made read-only on construction, so a message can be handed between threads and
kept in logs without being changed behind the holder's back.

``t_avail`` is not sent on a wire: a sensor model sets it to the time the sample is released
(t_meas + latency); a receiver sets it to its own arrival stamp when it decodes the sample.
The wire layouts (zenoh payloads, CAN frames) are defined once in ``auv/bus/wire.py``.

The classes are frozen dataclasses (fields, defaults, ``repr``, ``==``, ``replace`` as
dataclasses have them) with a hand-written ``__init__`` of the same signature: a frozen
dataclass's own sets each field through ``object.__setattr__``, which cost more than the
rest of a sample (one is made per sensor sample and per truth state); this one fills the
instance's ``__dict__`` at once. ``__post_init__`` (called by it) makes the arrays.
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np


def _frozen(obj, *names: str) -> None:
    """Replace the named fields of ``obj`` by read-only float64 copies."""
    d = obj.__dict__
    for name in names:
        a = np.array(d[name], dtype=float)
        a.setflags(write=False)
        d[name] = a


@functools.lru_cache(maxsize=None)
def _defaults(cls: type) -> dict:
    """The default values of a message class's fields (fields without one are always given)."""
    return {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}


def adopt(cls: type, **fields):
    """The message ``cls(**fields)`` for a maker that owns its arrays: every array field given
    must be a float64 array of the right shape that nothing else holds; they are made read-only
    in place instead of being copied (what ``cls`` does otherwise). Fields not given take
    their defaults. For the sensor models' per-sample path."""
    obj = object.__new__(cls)
    d = obj.__dict__
    d.update(_defaults(cls))
    for v in fields.values():
        if type(v) is np.ndarray:
            v.flags.writeable = False
    d.update(fields)
    return obj


@dataclass(frozen=True, init=False)
class InsSample:
    t_meas: float
    t_avail: float
    euler: np.ndarray        # rad, (phi, theta, psi)
    omega: np.ndarray        # rad/s, body rates (p, q, r)
    velocity: np.ndarray     # m/s, body linear velocity (u, v, w)
    position_dr: np.ndarray  # m, NED dead-reckoned position (drifts)
    seq: int = 0
    vehicle: int = 0
    kind: str = "ins"

    def __init__(self, t_meas: float, t_avail: float, euler: np.ndarray, omega: np.ndarray,
                 velocity: np.ndarray, position_dr: np.ndarray, seq: int = 0, vehicle: int = 0,
                 kind: str = "ins") -> None:
        self.__dict__.update(t_meas=t_meas, t_avail=t_avail, euler=euler, omega=omega,
                             velocity=velocity, position_dr=position_dr, seq=seq, vehicle=vehicle,
                             kind=kind)
        self.__post_init__()

    def __post_init__(self) -> None:
        _frozen(self, "euler", "omega", "velocity", "position_dr")


@dataclass(frozen=True, init=False)
class DepthSample:
    t_meas: float
    t_avail: float
    depth: float             # m, positive down
    seq: int = 0
    vehicle: int = 0
    kind: str = "depth"

    def __init__(self, t_meas: float, t_avail: float, depth: float, seq: int = 0,
                 vehicle: int = 0, kind: str = "depth") -> None:
        self.__dict__.update(t_meas=t_meas, t_avail=t_avail, depth=depth, seq=seq,
                             vehicle=vehicle, kind=kind)


@dataclass(frozen=True, init=False)
class BeaconFix:
    t_meas: float            # time the vehicle was at `position`
    t_avail: float           # time the fix reaches the vehicle (acoustic travel + processing)
    position: np.ndarray     # m, NED
    sigma: float             # m, the sensor's stated 1-sigma (range-dependent)
    seq: int = 0
    vehicle: int = 0
    kind: str = "beacon"

    def __init__(self, t_meas: float, t_avail: float, position: np.ndarray, sigma: float,
                 seq: int = 0, vehicle: int = 0, kind: str = "beacon") -> None:
        self.__dict__.update(t_meas=t_meas, t_avail=t_avail, position=position, sigma=sigma,
                             seq=seq, vehicle=vehicle, kind=kind)
        self.__post_init__()

    def __post_init__(self) -> None:
        _frozen(self, "position")


@dataclass(frozen=True, init=False)
class GnssFix:
    """A GNSS receiver's position fix, taken only while the antenna is at the surface.

    A receiver gives latitude / longitude; the vehicle converts it about its NED origin
    (``auv.vehicle.geo``), so the fix is carried as a NED position, as a beacon fix is. The down
    component is the true depth z of the body origin at ``t_meas`` (not a measurement: GNSS
    height is too coarse to be one, the observers use the horizontal components only).
    """

    t_meas: float            # time the antenna was at `position`
    t_avail: float           # time the fix leaves the receiver (t_meas + latency)
    position: np.ndarray     # m, NED (north, east: measured; down: see above)
    sigma: float             # m, the receiver's stated horizontal 1-sigma per axis
    seq: int = 0
    vehicle: int = 0
    kind: str = "gnss"

    def __init__(self, t_meas: float, t_avail: float, position: np.ndarray, sigma: float,
                 seq: int = 0, vehicle: int = 0, kind: str = "gnss") -> None:
        self.__dict__.update(t_meas=t_meas, t_avail=t_avail, position=position, sigma=sigma,
                             seq=seq, vehicle=vehicle, kind=kind)
        self.__post_init__()

    def __post_init__(self) -> None:
        _frozen(self, "position")


@dataclass(frozen=True, init=False)
class PowerSample:
    """The battery monitor's reading (a power module on the battery bus, as ArduSub's
    BATT_MONITOR): terminal voltage, current drawn, charge drawn since the start, and the
    state of charge the monitor estimates from it."""

    t_meas: float
    t_avail: float
    voltage: float           # V at the battery terminals
    current: float           # A drawn (>= 0)
    consumed_ah: float       # Ah drawn since the start of the run
    remaining: float         # state of charge, 0..1
    seq: int = 0
    vehicle: int = 0
    kind: str = "power"

    def __init__(self, t_meas: float, t_avail: float, voltage: float, current: float,
                 consumed_ah: float, remaining: float, seq: int = 0, vehicle: int = 0,
                 kind: str = "power") -> None:
        self.__dict__.update(t_meas=t_meas, t_avail=t_avail, voltage=voltage, current=current,
                             consumed_ah=consumed_ah, remaining=remaining, seq=seq,
                             vehicle=vehicle, kind=kind)


PositionFix = BeaconFix | GnssFix      # horizontal position fixes (observers take both alike)
SensorSample = InsSample | DepthSample | BeaconFix | GnssFix | PowerSample


@dataclass(frozen=True, init=False)
class ThrusterCommand:
    """Thruster forces for one control tick: N, one per thruster, never a generalised force.

    ``tick`` is the control tick k that produced it (the lockstep handshake matches on it);
    ``t`` is that tick's time.
    """

    t: float
    tick: int
    thrust: np.ndarray       # N, (n_thr,)
    seq: int = 0
    vehicle: int = 0
    kind: str = "thrusters"

    def __init__(self, t: float, tick: int, thrust: np.ndarray, seq: int = 0, vehicle: int = 0,
                 kind: str = "thrusters") -> None:
        self.__dict__.update(t=t, tick=tick, thrust=thrust, seq=seq, vehicle=vehicle, kind=kind)
        self.__post_init__()

    def __post_init__(self) -> None:
        _frozen(self, "thrust")


@dataclass(frozen=True, init=False)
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
    kind: str = "truth"

    def __init__(self, t: float, position: np.ndarray, quaternion: np.ndarray, euler: np.ndarray,
                 nu: np.ndarray, thrust: np.ndarray, tau: np.ndarray, b: np.ndarray,
                 kind: str = "truth") -> None:
        self.__dict__.update(t=t, position=position, quaternion=quaternion, euler=euler, nu=nu,
                             thrust=thrust, tau=tau, b=b, kind=kind)

    @property
    def eta(self) -> np.ndarray:
        return np.concatenate([self.position, self.euler])
