"""Messages <-> CAN frames, with cantools and the shipped ``configs/can/auv.dbc``.

The frame layout (ids, multiplexing, bits, resolution, range of every signal) is the table in
``bus/can_layout.py``. This module:
- ``CanCodec.encode(msg, seq)``: the frames ``[(arbitration_id, 8 bytes), ...]`` of one
  message. Every value is checked against the range its signal can hold and a value outside
  raises ``CanRangeError`` naming the signal, the value, the range and the resolution; only
  the rolling counters (ROLL / SEQ, thrusters' tick, the tick's sample counts) are sent
  modulo 2^bits, by design. ``truth`` is not carried on CAN (simulation-only logging).
- ``CanReceiver.feed(frame)``: takes frames one at a time, reassembles multiplexed messages,
  unwraps the rolling counters, rebuilds the message with ``wire.build`` (the same classes,
  finiteness and range checks as the byte codec) and hands it to ``sink.put(kind, msg)``; a
  bad frame goes to ``sink.reject(kind, reason)`` with a reason of ``id`` (kind ``unknown``),
  ``vehicle``, ``size``, ``malformed``, ``incomplete``, ``version``, ``nonfinite``, ``range``.
  It never raises.

A round trip changes a value by at most half its signal's resolution (time: 5e-5 s), so a
lockstep run over CAN differs from the in-process run only by this quantisation.
"""
from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any, Callable, Iterable, Protocol

import cantools
import numpy as np

from . import wire
from .can_layout import (FRAME_ID_MASK, LAYOUT, MUX_BITS, ROLL_BITS, SEQ_BITS, VEHICLE_MASK,
                         Frame, Sig)

DBC_PATH = Path(__file__).resolve().parents[1] / "configs/can/auv.dbc"
NOT_ON_CAN = ("truth",)


class CanRangeError(ValueError):
    """A value does not fit its CAN signal (raised at encode time, never wrapped)."""


class Sink(Protocol):
    def put(self, kind: str, payload: Any) -> bool | None: ...
    def reject(self, kind: str, reason: str) -> None: ...


def load_database(path: Path | str = DBC_PATH) -> cantools.database.can.Database:
    """The shipped DBC, with the vehicle bits masked off for id look-ups."""
    return cantools.database.load_file(str(path), frame_id_mask=FRAME_ID_MASK)


def n_parts(frame: Frame, n_thr: int) -> int:
    """Parts one message of this kind has for ``n_thr`` thrusters."""
    if frame.kind == "thrusters":
        return 1 + math.ceil(n_thr / 4)
    return len(frame.parts)


class CanCodec:
    """Frame codec for one vehicle (its id 0..15 and thruster count 1..8)."""

    def __init__(self, vehicle: int = 0, n_thr: int = 4, dbc_path: Path | str = DBC_PATH) -> None:
        if not 0 <= vehicle <= VEHICLE_MASK:
            raise ValueError(f"CAN vehicle id must be 0..{VEHICLE_MASK}, got {vehicle}")
        if not 1 <= n_thr <= wire.MAX_THRUSTERS:
            raise ValueError(f"1..{wire.MAX_THRUSTERS} thrusters, got {n_thr}")
        self.vehicle, self.n_thr = vehicle, n_thr
        self.db = load_database(dbc_path)
        self.frames = LAYOUT
        self.kind_of_name = {n: k for k, f in LAYOUT.items() for n in f.ids()}
        # the cantools message of each kind, looked up by frame id as a receiver does (the
        # per-role control messages share one layout)
        self.dbc_msg = {k: self.db.get_message_by_frame_id(f.base_id) for k, f in LAYOUT.items()}
        for k, f in LAYOUT.items():
            for name, base in f.ids().items():
                m = self.db.get_message_by_frame_id(base)
                if m.name != name:
                    raise ValueError(f"{dbc_path}: frame {base:#x} is {m.name}, expected {name} "
                                     "(regenerate with python -m bus.can_layout)")
        self.parts = {k: n_parts(f, n_thr) for k, f in LAYOUT.items()}

    def frame_id(self, kind: str, role: int | None = None) -> int:
        f = LAYOUT[kind]
        if f.role_ids:
            if role not in range(1, len(f.role_ids) + 1):
                raise CanRangeError(f"{kind}.role = {role} has no CAN id (roles 1..{len(f.role_ids)})")
            return f.role_ids[role - 1] + self.vehicle
        return f.base_id + self.vehicle

    # -- encode --------------------------------------------------------------------------
    def _value(self, msg: Any, spec: wire.Spec, s: Sig) -> float:
        if s.field == "t":
            return float(getattr(msg, spec.time_attr))
        if s.field == "version":
            return float(wire.VERSION)
        if s.field == "thrust" and s.index >= self.n_thr:
            return 0.0
        v = getattr(msg, s.field)
        if isinstance(v, np.ndarray) or isinstance(v, (list, tuple)):
            return float(v[s.index])
        return float(v)

    def encode(self, msg: Any, seq: int) -> list[tuple[int, bytes]]:
        """The frames of ``msg`` as ``(arbitration_id, data)``, in sending order."""
        kind = msg.kind
        if kind in NOT_ON_CAN:
            raise ValueError(f"{kind} is not carried on CAN (simulation-only logging)")
        frame = LAYOUT[kind]
        spec = wire.SPECS[kind]
        if kind == "thrusters" and len(msg.thrust) != self.n_thr:
            raise ValueError(f"thrusters: {len(msg.thrust)} values, this codec has n_thr = {self.n_thr}")
        dbc_msg = self.dbc_msg[kind]
        fid = self.frame_id(kind, getattr(msg, "role", None))
        out = []
        for m in range(self.parts[kind]):
            if frame.multiplexed:
                sig = {"MUX": m, "ROLL": seq & ((1 << ROLL_BITS) - 1)}
            else:
                sig = {"SEQ": seq & ((1 << SEQ_BITS) - 1)}
            for s in frame.parts[m]:
                v = self._value(msg, spec, s)
                if not math.isfinite(v):
                    raise CanRangeError(f"{kind}.{s.name} = {v} is not finite")
                if s.wrap:
                    v = float(int(v) % (1 << s.bits))
                elif not s.lo <= v <= s.hi:
                    raise CanRangeError(
                        f"{kind}.{s.name} = {v:g} {s.unit} outside the CAN range [{s.lo:g}, {s.hi:g}] "
                        f"({'int' if s.signed else 'u'}{s.bits} at {s.scale:g} {s.unit})".rstrip())
                sig[s.name] = v
            out.append((fid, dbc_msg.encode(sig, strict=False)))
        return out


class CanReceiver:
    """Reassembles frames into messages for one vehicle and hands them to ``sink``."""

    def __init__(self, codec: CanCodec, sink: Sink, subscribe: Iterable[str],
                 clock: Callable[[], float] | None = None) -> None:
        self.codec = codec
        self.sink = sink
        self.subscribe = frozenset(subscribe)
        unknown = self.subscribe - set(LAYOUT)
        if unknown:
            raise ValueError(f"not carried on CAN: {sorted(unknown)} (CAN kinds: {sorted(LAYOUT)})")
        self.clock = clock or getattr(sink, "clock", None) or (lambda: 0.0)
        self.ignored: Counter = Counter()             # frames of kinds not subscribed
        # per DBC message (control: per sender role), since each has its own sequence
        self._asm: dict[str, list] = {}               # name -> [roll, next mux, values]
        self._orphan: dict[str, int] = {}             # name -> roll of the last counted stray part
        self._last: dict[str, dict[str, int]] = {}    # name -> last unwrapped counters

    def feed(self, arbitration_id: int, data: bytes | bytearray, is_extended: bool = False,
             is_remote: bool = False, is_error: bool = False) -> None:
        try:
            self._feed(arbitration_id, bytes(data), is_extended, is_remote, is_error)
        except Exception:                              # never into the receive thread
            self.sink.reject("unknown", "malformed")

    def _feed(self, fid: int, data: bytes, is_extended: bool, is_remote: bool, is_error: bool) -> None:
        if is_error:
            self.sink.reject("unknown", "error_frame")
            return
        if is_extended or fid > 0x7FF:
            self.sink.reject("unknown", "id")
            return
        try:
            name = self.codec.db.get_message_by_frame_id(fid).name
            kind = self.codec.kind_of_name[name]
        except KeyError:
            self.sink.reject("unknown", "id")
            return
        if kind not in self.subscribe:
            self.ignored[kind] += 1
            return
        if fid & VEHICLE_MASK != self.codec.vehicle:
            self.sink.reject(kind, "vehicle")
            return
        if is_remote or len(data) != 8:
            self.sink.reject(kind, "size" if not is_remote else "malformed")
            return
        frame = LAYOUT[kind]
        dbc_msg = self.codec.dbc_msg[kind]
        if not frame.multiplexed:
            vals = dbc_msg.decode(data, decode_choices=False)
            self._finish(kind, name, data[0], 1 << SEQ_BITS, vals)
            return
        mux, roll = data[0] & ((1 << MUX_BITS) - 1), data[0] >> MUX_BITS
        n = self.codec.parts[kind]
        if mux >= n:
            self.sink.reject(kind, "malformed")
            return
        a = self._asm.get(name)
        if mux == 0:
            if a is not None:
                self.sink.reject(kind, "incomplete")       # the previous message lost its tail
            a = self._asm[name] = [roll, 0, {}]
            self._orphan.pop(name, None)
        elif a is None or a[0] != roll or a[1] != mux:
            if a is not None:                              # a part is missing
                self.sink.reject(kind, "incomplete")
                del self._asm[name]
                if a[0] == roll:
                    self._orphan[name] = roll
            if self._orphan.get(name) != roll:             # a stray part of a message without part 0
                self.sink.reject(kind, "incomplete")
                self._orphan[name] = roll
            return
        a[2].update(dbc_msg.decode(data, decode_choices=False))
        a[1] = mux + 1
        if a[1] == n:
            del self._asm[name]
            self._finish(kind, name, roll, 1 << ROLL_BITS, a[2])

    @staticmethod
    def _unwrap(last: int | None, raw: int, modulus: int) -> int:
        return raw if last is None else last + ((raw - last) % modulus)

    def _finish(self, kind: str, name: str, roll: int, modulus: int, vals: dict[str, Any]) -> None:
        frame = LAYOUT[kind]
        spec = wire.SPECS[kind]
        last = self._last.get(name, {})
        new = {"seq": self._unwrap(last.get("seq"), int(roll), modulus)}
        by_field: dict[str, dict[int, float]] = {}
        for part in frame.parts[:self.codec.parts[kind]]:
            for s in part:
                v = vals[s.name]
                if s.wrap:
                    v = new[s.name] = self._unwrap(last.get(s.name), int(v), 1 << s.bits)
                by_field.setdefault(s.field, {})[s.index] = v
        if kind == "control" and int(by_field["version"][0]) != wire.VERSION:
            self.sink.reject(kind, "version")
            return
        flat: list[float] = []
        for f in spec.fields:
            n = self.codec.n_thr if f.n == "thr" else f.n
            got = by_field[f.name]
            flat.extend(float(got[i]) for i in range(n))
        try:
            msg = wire.build(spec, flat, self.codec.n_thr, float(by_field["t"][0]), new["seq"],
                             self.codec.vehicle, self.clock())
        except wire.WireError as exc:
            self.sink.reject(kind, exc.reason)
            return
        if self.sink.put(kind, msg) is not False:      # commit the counters only when accepted
            self._last[name] = new
