"""The wire definition of every message, once, for every transport.

Each message type has one ``Spec``: a type id, the fields with their length, unit and
plausible range, and the dataclass it decodes to. Two encodings derive from it:
- zenoh (and any byte transport): ``encode`` / ``decode`` below, full float64 precision
  (a lockstep run over zenoh is bit-identical to the in-process run);
- CAN frames: ``bus/can_codec.py`` packs the same fields into the frames of
  ``configs/can/auv.dbc`` with a stated resolution per signal.

Byte layout (little endian): a 16-byte header ``version u8, type u8, vehicle u8, flags u8,
seq u32, t f64`` and then the fields as float64, in the order of the spec. ``decode`` checks
size, version, type, vehicle, finiteness and ranges, and raises ``WireError`` with a short
reason that receivers count per topic; it never returns a half-checked message. Time order
(non-decreasing t, increasing seq) is per topic and is checked by the receiver (``Inbox``).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vehicle.messages import (BeaconFix, DepthSample, GnssFix, InsSample, PlantState, PowerSample,
                              ThrusterCommand)

# 2: the gnss message, and n_gnss in the tick; 3: the power message (battery monitor), and
# n_power in the tick (a node of another version is refused)
VERSION = 3
HEADER = struct.Struct("<BBBBId")
MAX_THRUSTERS = 8


class WireError(ValueError):
    """A received payload is not a valid message; ``reason`` is the counter it goes to."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class Tick:
    """Lockstep tick k: the plant has integrated to ``t`` and has sent, since the start,
    ``n_ins`` / ``n_depth`` / ``n_beacon`` / ``n_gnss`` / ``n_power`` samples (cumulative, so
    a receiver knows when it has all of them). ``final`` marks the last tick of the run.
    (``n_gnss`` and ``n_power`` come after ``final`` in the dataclass so that positional
    constructions keep their meaning; on the wire they follow ``n_beacon``.)"""

    t: float
    tick: int
    n_ins: int
    n_depth: int
    n_beacon: int
    final: bool = False
    n_gnss: int = 0
    n_power: int = 0
    seq: int = 0
    vehicle: int = 0
    kind: str = "tick"


# Control events and roles (ready handshake, start, end of run)
READY, START, END, SAFE = 1, 2, 3, 4
PLANT, AUTOPILOT = 1, 2
EVENTS = {READY: "ready", START: "start", END: "end", SAFE: "safe"}


@dataclass(frozen=True)
class Control:
    t: float
    event: int
    role: int
    pid: int = 0
    seq: int = 0
    vehicle: int = 0
    kind: str = "control"


@dataclass(frozen=True)
class Field:
    name: str
    n: int | str            # number of float64s, or "thr" for the thruster count
    unit: str
    lo: float
    hi: float
    integer: bool = False   # an int (or bool) on the Python side


@dataclass(frozen=True)
class Spec:
    kind: str               # also the last part of the topic name
    type_id: int
    cls: type
    time_attr: str          # "t_meas" for samples, "t" otherwise
    fields: tuple[Field, ...]
    topic: str              # key expression suffix: auv/<vehicle>/<topic>
    defaults: dict[str, Any] = field(default_factory=dict)

    def length(self, n_thr: int) -> int:
        return sum(n_thr if f.n == "thr" else f.n for f in self.fields)


_BIG = 1e6           # m: a plausible position anywhere in a survey area
SPECS: dict[str, Spec] = {s.kind: s for s in (
    Spec("ins", 1, InsSample, "t_meas", (
        Field("euler", 3, "rad", -3.2, 3.2), Field("omega", 3, "rad/s", -10.0, 10.0),
        Field("velocity", 3, "m/s", -20.0, 20.0), Field("position_dr", 3, "m", -_BIG, _BIG)),
        "sensors/ins"),
    Spec("depth", 2, DepthSample, "t_meas", (Field("depth", 1, "m", -100.0, 12000.0),),
         "sensors/depth"),
    Spec("beacon", 3, BeaconFix, "t_meas", (
        Field("position", 3, "m", -_BIG, _BIG), Field("sigma", 1, "m", 0.0, 1000.0)),
        "sensors/beacon"),
    Spec("gnss", 8, GnssFix, "t_meas", (
        Field("position", 3, "m", -_BIG, _BIG), Field("sigma", 1, "m", 0.0, 1000.0)),
        "sensors/gnss"),
    Spec("power", 9, PowerSample, "t_meas", (
        Field("voltage", 1, "V", 0.0, 1000.0), Field("current", 1, "A", 0.0, 1000.0),
        Field("consumed_ah", 1, "Ah", 0.0, 1e4), Field("remaining", 1, "", 0.0, 1.0)),
        "sensors/power"),
    Spec("thrusters", 4, ThrusterCommand, "t", (
        Field("tick", 1, "", 0, 2 ** 40, integer=True), Field("thrust", "thr", "N", -1e4, 1e4)),
        "actuators/thrusters"),
    Spec("truth", 5, PlantState, "t", (
        Field("position", 3, "m", -_BIG, _BIG), Field("quaternion", 4, "", -1.01, 1.01),
        Field("euler", 3, "rad", -3.2, 3.2), Field("nu", 6, "m/s, rad/s", -100.0, 100.0),
        Field("thrust", "thr", "N", -1e4, 1e4), Field("tau", 6, "N, N m", -1e5, 1e5),
        Field("b", 6, "N, N m", -1e5, 1e5)),
        "truth"),
    Spec("tick", 6, Tick, "t", (
        Field("tick", 1, "", 0, 2 ** 40, integer=True), Field("n_ins", 1, "", 0, 2 ** 40, integer=True),
        Field("n_depth", 1, "", 0, 2 ** 40, integer=True), Field("n_beacon", 1, "", 0, 2 ** 40, integer=True),
        Field("n_gnss", 1, "", 0, 2 ** 40, integer=True), Field("n_power", 1, "", 0, 2 ** 40, integer=True),
        Field("final", 1, "", 0, 1, integer=True)),
        "sim/tick"),
    Spec("control", 7, Control, "t", (
        Field("event", 1, "", 1, 4, integer=True), Field("role", 1, "", 1, 2, integer=True),
        Field("pid", 1, "", 0, 2 ** 32, integer=True)),
        "sim/control"),
)}
BY_TYPE = {s.type_id: s for s in SPECS.values()}
SAMPLE_KINDS = ("ins", "depth", "beacon", "gnss", "power")


def spec_of(msg: Any) -> Spec:
    return SPECS[msg.kind]


def key(vehicle: int | str, kind: str) -> str:
    """The zenoh key expression of a message kind, e.g. ``auv/0/sensors/ins``."""
    return f"auv/{vehicle}/{SPECS[kind].topic}"


def values(msg: Any, spec: Spec) -> list[float]:
    """The spec's fields of ``msg`` flattened to floats (shared with the CAN codec)."""
    out: list[float] = []
    for f in spec.fields:
        v = getattr(msg, f.name)
        if f.n == 1 and not isinstance(v, np.ndarray):
            out.append(float(v))
        else:
            out.extend(float(x) for x in np.asarray(v).ravel())
    return out


def build(spec: Spec, flat: list[float] | np.ndarray, n_thr: int, t: float, seq: int,
          vehicle: int, t_arrival: float) -> Any:
    """Check finiteness and ranges of decoded field values and build the message
    (shared with the CAN codec). Raises WireError('nonfinite' | 'range')."""
    kw: dict[str, Any] = {}
    i = 0
    if not math.isfinite(t):
        raise WireError("nonfinite", "time")
    for f in spec.fields:
        n = n_thr if f.n == "thr" else f.n
        chunk = flat[i:i + n]
        i += n
        for x in chunk:
            if not math.isfinite(x):
                raise WireError("nonfinite", f.name)
            if not f.lo <= x <= f.hi:
                raise WireError("range", f"{f.name} = {x:g} outside [{f.lo:g}, {f.hi:g}] {f.unit}")
        if f.integer:
            kw[f.name] = bool(chunk[0]) if f.name == "final" else int(chunk[0])
        elif f.n == 1:
            kw[f.name] = float(chunk[0])
        else:
            kw[f.name] = np.array(chunk, dtype=float)
    kw[spec.time_attr] = t
    if spec.time_attr == "t_meas":
        kw["t_avail"] = t_arrival
    if spec.cls is not PlantState:
        kw["seq"], kw["vehicle"] = seq, vehicle
    return spec.cls(**kw)


@dataclass(frozen=True)
class Codec:
    """Byte codec for one vehicle (its id and thruster count)."""

    vehicle: int = 0
    n_thr: int = 4

    def __post_init__(self) -> None:
        if not 0 <= self.vehicle <= 255:
            raise ValueError(f"vehicle id must be 0..255, got {self.vehicle}")
        if not 1 <= self.n_thr <= MAX_THRUSTERS:
            raise ValueError(f"1..{MAX_THRUSTERS} thrusters, got {self.n_thr}")

    def encode(self, msg: Any, seq: int) -> bytes:
        spec = spec_of(msg)
        flat = values(msg, spec)
        if len(flat) != spec.length(self.n_thr):
            raise ValueError(f"{spec.kind}: {len(flat)} values, expected {spec.length(self.n_thr)}")
        head = HEADER.pack(VERSION, spec.type_id, self.vehicle, 0, seq & 0xFFFFFFFF,
                           float(getattr(msg, spec.time_attr)))
        return head + np.asarray(flat, dtype="<f8").tobytes()

    def decode(self, data: bytes, t_arrival: float, expect: str | None = None) -> Any:
        """Decode and check one payload. ``expect`` is the kind the topic carries."""
        if len(data) < HEADER.size:
            raise WireError("size", f"{len(data)} bytes")
        version, type_id, vehicle, _flags, seq, t = HEADER.unpack_from(data)
        if version != VERSION:
            raise WireError("version", f"{version} (expected {VERSION})")
        spec = BY_TYPE.get(type_id)
        if spec is None or (expect is not None and spec.kind != expect):
            raise WireError("type", f"type id {type_id} on a {expect} topic")
        if vehicle != self.vehicle:
            raise WireError("vehicle", f"{vehicle} (this is vehicle {self.vehicle})")
        n = spec.length(self.n_thr)
        if len(data) != HEADER.size + 8 * n:
            raise WireError("size", f"{len(data)} bytes for {spec.kind} (expected {HEADER.size + 8 * n})")
        flat = np.frombuffer(data, dtype="<f8", offset=HEADER.size, count=n).tolist()
        return build(spec, flat, self.n_thr, t, seq, vehicle, t_arrival)
