"""Protobuf (proto3) wire bytes of the Foxglove well-known messages the viewer topics write at
view rate (``foxglove.PoseInFrame``, ``FrameTransforms``, ``SceneUpdate``, ``LocationFix``),
packed with ``struct``: bit for bit what the SDK's own ``Message(...).encode()`` gives
(``tests/test_viewer_bytes.py`` compares them), at a fraction of the cost of building the SDK's
objects and logging them through its typed channels (~1 us against ~10 per message, the
scene ~4 against ~21).

proto3 as the SDK (prost) writes it: fields in field-number order, a scalar left out when it
is its default (0, 0.0 or -0.0, "", False), a sub-message always written when present.
The schemas (field numbers, and the descriptor the channels advertise) are the SDK's
(``foxglove.messages.X.get_schema()``).
"""
from __future__ import annotations

import struct

_D = struct.Struct("<d")


_V1 = [bytes([i]) for i in range(128)]


def varint(n: int) -> bytes:
    if n < 128:
        return _V1[n]
    out = bytearray()
    while n > 0x7F:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def _tag(field: int, wire: int) -> bytes:
    return varint(field << 3 | wire)


_TAG_D = {f: _tag(f, 1) for f in range(1, 16)}      # fixed64 (double)
_TAG_L = {f: _tag(f, 2) for f in range(1, 16)}      # length-delimited
_TAG_V = {f: _tag(f, 0) for f in range(1, 16)}      # varint


def double(field: int, x: float) -> bytes:
    return _TAG_D[field] + _D.pack(x) if x != 0.0 else b""


def sub(field: int, payload: bytes) -> bytes:
    """A sub-message (always written, also when empty) or a non-empty string/bytes."""
    n = len(payload)
    return _TAG_L[field] + (_V1[n] if n < 128 else varint(n)) + payload


def string(field: int, s: str) -> bytes:
    return sub(field, s.encode()) if s else b""


def uint(field: int, n: int) -> bytes:
    return _TAG_V[field] + varint(n) if n else b""


def boolean(field: int, b: bool) -> bytes:
    return _TAG_V[field] + b"\x01" if b else b""


# ---------------------------------------------------------------------------- messages

def timestamp(t: float) -> bytes:
    """google.protobuf.Timestamp of a time in s (``auv.record.view.timestamp``'s rounding)."""
    t = max(t, 0.0)
    sec = int(t)
    nsec = min(int((t - sec) * 1e9 + 0.5), 999_999_999)
    return uint(1, sec) + uint(2, nsec)


def timestamp_ns(ns: int) -> bytes:
    """google.protobuf.Timestamp of a time in integer ns (>= 0)."""
    sec, nsec = divmod(ns, 1_000_000_000)
    return uint(1, sec) + uint(2, nsec)


_T1, _T2, _T3, _T4 = (_TAG_D[f] for f in (1, 2, 3, 4))
_pack = _D.pack


_V3 = struct.Struct("<BdBdBd")           # three doubles 1..3, none left out
_Q4 = struct.Struct("<BdBdBdBd")


def vector3(x: float, y: float, z: float) -> bytes:
    if x and y and z:                                   # (a float is false at 0.0 and -0.0)
        return _V3.pack(9, x, 17, y, 25, z)
    return ((_T1 + _pack(x) if x != 0.0 else b"") + (_T2 + _pack(y) if y != 0.0 else b"")
            + (_T3 + _pack(z) if z != 0.0 else b""))


def quaternion(x: float, y: float, z: float, w: float) -> bytes:
    if x and y and z and w:
        return _Q4.pack(9, x, 17, y, 25, z, 33, w)
    return ((_T1 + _pack(x) if x != 0.0 else b"") + (_T2 + _pack(y) if y != 0.0 else b"")
            + (_T3 + _pack(z) if z != 0.0 else b"") + (_T4 + _pack(w) if w != 0.0 else b""))


def pose(position: bytes, orientation: bytes) -> bytes:
    """foxglove.Pose of an encoded Vector3 and Quaternion."""
    return sub(1, position) + sub(2, orientation)


def pose_in_frame(stamp: bytes, frame_id: str, pose_: bytes) -> bytes:
    return sub(1, stamp) + string(2, frame_id) + sub(3, pose_)


def color(r: float, g: float, b: float, a: float) -> bytes:
    return double(1, r) + double(2, g) + double(3, b) + double(4, a)


def cylinder(pose_: bytes, size: bytes, bottom_scale: float, top_scale: float,
             color_: bytes) -> bytes:
    return (sub(1, pose_) + sub(2, size) + double(3, bottom_scale) + double(4, top_scale)
            + sub(5, color_))


def sphere(pose_: bytes, size: bytes, color_: bytes) -> bytes:
    return sub(1, pose_) + sub(2, size) + sub(3, color_)


def location_fix(stamp: bytes, frame_id: str, latitude: float, longitude: float,
                 altitude: float) -> bytes:
    """foxglove.LocationFix without covariance, heading, velocity or color (in field-number
    order, as the SDK writes it: timestamp and frame_id, numbered 6 and 7, last)."""
    return (double(1, latitude) + double(2, longitude) + double(3, altitude) + sub(6, stamp)
            + string(7, frame_id))
