"""Protobuf (proto3) wire bytes of the Foxglove well-known messages the viewer topics write at
view rate (``foxglove.PoseInFrame``, ``FrameTransforms``, ``SceneUpdate``, ``LocationFix``),
packed with ``struct``: bit for bit what the SDK's own ``Message(...).encode()`` gives
(``tests/test_viewer_bytes.py`` compares them), at a fraction of the cost of building the SDK's
objects and logging them through its typed channels (~1 us against ~10 per message, the
scene ~4 against ~21). ``pack_rows`` packs many messages of one kind at once (a batch run's
log): the same bytes, with numpy, a template per message shape.

proto3 as the SDK (prost) writes it: fields in field-number order, a scalar left out when it
is its default (0, 0.0 or -0.0, "", False), a sub-message always written when present.
The schemas (field numbers, and the descriptor the channels advertise) are the SDK's
(``foxglove.messages.X.get_schema()``).
"""
from __future__ import annotations

import struct

import numpy as np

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


# ---------------------------------------------------------------------------- many rows

def stamps(t) -> tuple[np.ndarray, np.ndarray]:
    """(sec, nsec) int64 arrays of ``timestamp``'s rounding of the times t (s), vectorised
    (the same float arithmetic, so the same integers)."""
    t = np.maximum(np.asarray(t, np.float64), 0.0)
    sec = np.floor(t)
    nsec = np.minimum(((t - sec) * 1e9 + 0.5).astype(np.int64), 999_999_999)
    return sec.astype(np.int64), nsec


def _varint_len(v: np.ndarray) -> np.ndarray:
    """Bytes of the varint of each 0 <= v < 2**42 (0 for 0: the field is left out)."""
    return sum((v >= (1 << (7 * i))).astype(np.int64) for i in range(6))


def _stamp_bytes(sec: np.ndarray, nsec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 13) uint8 and (n,) lengths: each row's Timestamp bytes (``timestamp``), left
    aligned: 0x08 and the varint of sec, then 0x10 and the varint of nsec, a field left out
    at 0 (sec < 2**42: at most 6 varint bytes; nsec < 10**9: at most 5)."""
    n = len(sec)
    ls, ln = _varint_len(sec), _varint_len(nsec)
    S = np.zeros((n, 13), np.uint8)
    rows = np.arange(n)
    for tag, v, lv, start in ((0x08, sec, ls, np.zeros(n, np.int64)),
                              (0x10, nsec, ln, np.where(ls > 0, ls + 1, 0))):
        there = lv > 0
        S[rows[there], start[there]] = tag
        for i in range(6):                                 # byte i of the varint
            put = lv > i
            byte = (v[put] >> (7 * i)) & 0x7F | np.where(lv[put] - 1 > i, 0x80, 0)
            S[rows[put], start[put] + 1 + i] = byte
    return S, np.where(ls > 0, ls + 1, 0) + np.where(ln > 0, ln + 1, 0)


_SENT_A = _D.unpack(b"\x11" * 8)[0]
_FEW = 12          # rows of a shape below which a template (some 20 numpy calls) costs more
_MARK = [_D.unpack(bytes([0x40 + j]) * 8)[0] for j in range(48)]


def pack_rows(encode, t, values, variant=None) -> list[bytes]:
    """Many messages of one kind at once: ``encode(stamp, values, variant)`` -> bytes is the
    per-message encoder (a Timestamp's bytes, a list of floats it writes unchanged, an int
    that picks constant parts); row i of the result is ``encode(timestamp(t[i]),
    values[i].tolist(), variant[i])``, bit for bit, built without calling it per row.

    Rows of one shape (their stamp's byte length, which values are 0.0 and so left out, the
    variant) are the same bytes but for the stamp and the values: per shape the encoder is
    called three times with sentinel values to find where they go, then every row of that
    shape is the template with its stamp and values copied in (a few numpy calls). A shape of
    a few rows only is encoded row by row."""
    V = np.asarray(values, np.float64)
    n = len(V)
    if n == 0:
        return []
    V = V.reshape(n, -1)
    k = V.shape[1]
    var = np.zeros(n, np.int64) if variant is None else np.asarray(variant, np.int64).reshape(n)
    if k > 48 or var.min() < 0 or var.max() >= 1 << (52 - k):
        raise ValueError(f"pack_rows: {k} values and variants up to {var.max()} do not fit a shape key")
    sec, nsec = stamps(t)
    S, L = _stamp_bytes(sec, nsec)
    Z = V == 0.0                                          # 0.0 and -0.0: left out
    key = L | (Z.astype(np.int64) << np.arange(4, 4 + k)).sum(axis=1) | var << (4 + k)
    order = np.argsort(key, kind="stable")                # the rows of a shape: one slice
    key, S, V = key[order], S[order], V[order]
    cut = np.flatnonzero(np.diff(key)) + 1
    out = np.empty(n, dtype=object)
    for a, b in zip(np.r_[0, cut].tolist(), np.r_[cut, n].tolist()):
        sk = int(key[a])
        gl, gv = sk & 15, sk >> (4 + k)
        if b - a <= _FEW:                       # a rare shape: encoded row by row
            out[order[a:b]] = [encode(S[i, :gl].tobytes(), V[i].tolist(), gv) for i in range(a, b)]
            continue
        gz = [bool(sk >> (4 + j) & 1) for j in range(k)]
        base = [0.0 if z else _SENT_A for z in gz]
        T1 = np.frombuffer(encode(b"\x33" * gl, base, gv), np.uint8)
        # the stamp's bytes: those that change with it; the values': those that change when
        # value j is the double of eight bytes 0x40 + j (which says whose they are)
        at_stamp = np.flatnonzero(T1 != np.frombuffer(encode(b"\x44" * gl, base, gv), np.uint8))
        T2 = np.frombuffer(encode(b"\x33" * gl, [0.0 if z else _MARK[j] for j, z in enumerate(gz)],
                                  gv), np.uint8)
        d = np.flatnonzero(T1 != T2).reshape(-1, 8)
        cols = T2[d[:, 0]].astype(np.int64) - 0x40
        if (sorted(cols.tolist()) != [j for j in range(k) if not gz[j]]
                or (d != d[:, :1] + np.arange(8)).any() or (T2[d] != T2[d[:, :1]]).any()):
            raise ValueError("pack_rows: the encoder does not write each value as one double")
        if (len(at_stamp) % gl if gl else len(at_stamp)) != 0:
            raise ValueError("pack_rows: the encoder does not write the stamp whole")
        B = np.tile(T1, (b - a, 1))
        if gl:                                  # every copy of the stamp (runs of gl bytes)
            B[:, at_stamp] = np.tile(S[a:b, :gl], len(at_stamp) // gl)
        if len(cols):
            B[:, d.reshape(-1)] = np.ascontiguousarray(V[a:b, cols]).view(np.uint8)
        blob, W = B.tobytes(), B.shape[1]
        r = int(order[a])                       # the shape's first row, encoded as it is
        stamp = timestamp_ns(int(sec[r]) * 1_000_000_000 + int(nsec[r]))
        if blob[:W] != encode(stamp, V[a].tolist(), gv):
            raise ValueError("pack_rows: the encoder's bytes depend on its values otherwise")
        out[order[a:b]] = [blob[i:i + W] for i in range(0, (b - a) * W, W)]
    return out.tolist()
