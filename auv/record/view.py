"""The Foxglove well-known messages of the viewer topics (``auv.record.topics``): frames, poses,
the vehicle's scene (hull as a capsule, thrust arrows), its location from the NED origin (as
protobuf bytes, ``auv.record.pb``), the mission as GeoJSON and log lines (SDK objects: rare).

Frames: Foxglove's ``world`` is z-up; ``ned`` is ``world`` rotated pi about x (x north,
y east... seen from above with z down), so a NED position and a body -> NED quaternion go
into a pose in ``ned`` unchanged; ``base_link`` is the body frame (x forward, z down).
"""
from __future__ import annotations

import json
import math

import numpy as np
from foxglove.messages import (FrameTransforms, GeoJson, LocationFix, Log, LogLevel,
                               PoseInFrame, SceneUpdate, Timestamp)

from auv.vehicle.geo import ned_to_geodetic
from auv.vehicle.mission import Origin

from . import pb
from .topics import FRAME_BODY, FRAME_NED, FRAME_WORLD

_NED_IN_WORLD = pb.quaternion(1.0, 0.0, 0.0, 0.0)            # pi about x
_ZERO = pb.vector3(0.0, 0.0, 0.0)
_IDENTITY = pb.quaternion(0.0, 0.0, 0.0, 1.0)
_CYL_ALONG_X = pb.quaternion(0.0, math.sqrt(0.5), 0.0, math.sqrt(0.5))   # z -> x
_HULL = pb.color(0.95, 0.75, 0.1, 1.0)
_PUSH = pb.color(0.1, 0.6, 1.0, 0.9)
_PULL = pb.color(1.0, 0.3, 0.2, 0.9)
_LEVELS = {"DEBUG": LogLevel.Debug, "INFO": LogLevel.Info, "WARNING": LogLevel.Warning,
           "ERROR": LogLevel.Error, "FATAL": LogLevel.Fatal}

# the schemas of the viewer topics written as protobuf bytes (``auv.record.pb``)
SCHEMAS = {"/tf": FrameTransforms.get_schema(), "/viz/pose": PoseInFrame.get_schema(),
           "/viz/estimate": PoseInFrame.get_schema(), "/viz/reference": PoseInFrame.get_schema(),
           "/viz/scene": SceneUpdate.get_schema(), "/viz/fix": LocationFix.get_schema()}


def timestamp(t: float) -> bytes:
    """A Timestamp (s, ns) of a time in s, never negative."""
    return pb.timestamp(t)


def pose(position, quaternion) -> tuple[bytes, bytes]:
    """(translation, rotation) of a pose in ned: NED position (m), body -> NED quaternion
    scalar first (w, x, y, z); a Vector3 and a Quaternion."""
    x, y, z = np.asarray(position, float).tolist()
    w, qx, qy, qz = np.asarray(quaternion, float).tolist()
    return pb.vector3(x, y, z), pb.quaternion(qx, qy, qz, w)


def quat_of_euler(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """Body -> NED unit quaternion (w, x, y, z) of the ZYX Euler angles, on floats (as
    ``auv.vehicle.kinematics.quat_from_euler``, without the array)."""
    cf, sf = math.cos(0.5 * phi), math.sin(0.5 * phi)
    ct, st = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cp, sp = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cf * ct * cp + sf * st * sp, sf * ct * cp - cf * st * sp,
            cf * st * cp + sf * ct * sp, cf * ct * sp - sf * st * cp)


def pose_euler(eta: list[float]) -> tuple[bytes, bytes]:
    """``pose`` of a pose eta = (x, y, z, phi, theta, psi) as floats (``quat_of_euler``)."""
    w, x, y, z = quat_of_euler(eta[3], eta[4], eta[5])
    return pb.vector3(eta[0], eta[1], eta[2]), pb.quaternion(x, y, z, w)


def pose_values(position, quaternion) -> np.ndarray:
    """(n, 7) rows (x, y, z, qx, qy, qz, qw) of NED positions (n, 3) and body -> NED
    quaternions (n, 4) scalar first: the values of ``poses_in_frame`` and ``transforms_rows``."""
    P = np.asarray(position, float).reshape(-1, 3)
    Q = np.asarray(quaternion, float).reshape(-1, 4)
    return np.column_stack((P, Q[:, 1:], Q[:, :1]))


def euler_pose_values(eta) -> np.ndarray:
    """``pose_values`` of poses eta (n, 6) = (x, y, z, phi, theta, psi), the quaternion of
    ``quat_of_euler`` vectorised (numpy's sin and cos may differ from ``math``'s in the last
    bit)."""
    E = np.asarray(eta, float).reshape(-1, 6)
    c, s = np.cos(0.5 * E[:, 3:]), np.sin(0.5 * E[:, 3:])
    cf, ct, cp = c.T
    sf, st, sp = s.T
    return np.column_stack((E[:, :3], sf * ct * cp - cf * st * sp, cf * st * cp + sf * ct * sp,
                            cf * ct * sp - sf * st * cp, cf * ct * cp + sf * st * sp))


def _pose_row(v: list[float]) -> tuple[bytes, bytes]:
    """``pose`` of a row of ``pose_values`` (x, y, z, qx, qy, qz, qw)."""
    return pb.vector3(v[0], v[1], v[2]), pb.quaternion(v[3], v[4], v[5], v[6])


def _pif(stamp: bytes, v: list[float], _variant: int = 0) -> bytes:
    return pose_in_frame(stamp, _pose_row(v))


def _tf(stamp: bytes, v: list[float], _variant: int = 0) -> bytes:
    return transforms(stamp, _pose_row(v))


def poses_in_frame(t, values) -> list[bytes]:
    """The PoseInFrame of each row of ``pose_values`` at the times t (s): row i is
    ``pose_in_frame(timestamp(t[i]), ...)`` bit for bit (``pb.pack_rows``)."""
    return pb.pack_rows(_pif, t, values)


def transforms_rows(t, values) -> list[bytes]:
    """``transforms`` of each row of ``pose_values`` at the times t (s) (``pb.pack_rows``)."""
    return pb.pack_rows(_tf, t, values)


def pose_in_frame(stamp: bytes, p: tuple[bytes, bytes]) -> bytes:
    """A PoseInFrame in ned."""
    return pb.pose_in_frame(stamp, FRAME_NED, pb.pose(*p))


_WORLD_NED = pb.string(2, FRAME_WORLD) + pb.string(3, FRAME_NED) + pb.sub(4, _ZERO) + \
    pb.sub(5, _NED_IN_WORLD)
_NED_BODY = pb.string(2, FRAME_NED) + pb.string(3, FRAME_BODY)


def transforms(stamp: bytes, body: tuple[bytes, bytes]) -> bytes:
    """FrameTransforms (transforms = 1) of two FrameTransform (timestamp = 1, parent = 2,
    child = 3, translation = 4, rotation = 5): world -> ned (fixed, encoded once) and
    ned -> base_link (the vehicle's pose)."""
    sub = pb.sub
    st = sub(1, stamp)
    return (sub(1, st + _WORLD_NED)
            + sub(1, st + _NED_BODY + sub(4, body[0]) + sub(5, body[1])))


def _arrow_rotation(d: np.ndarray) -> bytes:
    """The rotation taking +x onto the unit vector d (shortest arc), a Quaternion."""
    w, y, z = 1.0 + d[0], -d[2], d[1]
    n = math.sqrt(w * w + y * y + z * z)
    if n < 1e-9:                                   # d = -x: half a turn about z
        return pb.quaternion(0.0, 0.0, 1.0, 0.0)
    return pb.quaternion(0.0, float(y / n), float(z / n), float(w / n))


class Scene:
    """The vehicle in base_link: the hull as a capsule (a cylinder and two end spheres along
    body x, encoded once) and one arrow per thruster along its thrust (reversed for reverse
    thrust, blue forward, red reverse), 1 m long at f_max; ``update`` gives a SceneUpdate."""

    def __init__(self, veh) -> None:
        L, d = veh.length, veh.diameter
        body = max(L - d, 1e-3)
        self.cylinders = [pb.cylinder(pb.pose(_ZERO, _CYL_ALONG_X), pb.vector3(d, d, body),
                                      1.0, 1.0, _HULL)]
        self.spheres = [pb.sphere(pb.pose(pb.vector3(s * body / 2, 0.0, 0.0), _IDENTITY),
                                  pb.vector3(d, d, d), _HULL) for s in (1.0, -1.0)]
        self.f_max = float(veh.f_max)
        self.poses = []                 # per thruster: (pose pushing, pose pulling)
        for r, dirn in zip(np.asarray(veh.thruster_positions, float),
                           np.asarray(veh.thruster_directions, float)):
            at = pb.vector3(float(r[0]), float(r[1]), float(r[2]))
            self.poses.append((pb.pose(at, _arrow_rotation(dirn)),
                               pb.pose(at, _arrow_rotation(-dirn))))
        # the constant parts of an ArrowPrimitive (pose = 1, shaft length = 2, diameter = 3,
        # head length = 4, diameter = 5, color = 6) and of the entity, encoded once
        self._arrow_parts = [((pb.sub(1, push), pb.double(3, 0.02), pb.double(5, 0.05) + pb.sub(6, _PUSH)),
                              (pb.sub(1, pull), pb.double(3, 0.02), pb.double(5, 0.05) + pb.sub(6, _PULL)))
                             for push, pull in self.poses]
        self._head = pb.string(2, FRAME_BODY) + pb.string(3, "vehicle") + pb.boolean(5, True)
        self._tail = (b"".join(pb.sub(9, s) for s in self.spheres)
                      + b"".join(pb.sub(10, c) for c in self.cylinders))

    def _encode(self, stamp: bytes, lengths: list[float], variant: int) -> bytes:
        """The SceneUpdate (entities = 2) of one SceneEntity (timestamp = 1, frame_id = 2,
        id = 3, frame_locked = 5, arrows = 7, spheres = 9, cylinders = 10): thruster i's
        arrow drawn when base-3 digit i of ``variant`` is 1 (pushing) or 2 (pulling), its
        shaft and head lengths ``lengths[2i]``, ``lengths[2i + 1]``."""
        arrows = []
        dbl, sub = pb.double, pb.sub
        for i, parts in enumerate(self._arrow_parts):
            state = variant // 3 ** i % 3
            if state:
                pose_, shaft_d, rest = parts[state - 1]
                arrows.append(sub(7, pose_ + dbl(2, lengths[2 * i]) + shaft_d
                                  + dbl(4, lengths[2 * i + 1]) + rest))
        return sub(2, sub(1, stamp) + self._head + b"".join(arrows) + self._tail)

    def _arrows(self, thrust: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(variant, lengths) of thrusts (n, thrusters): off at |f| <= 1e-6 (and NaN), 1 m
        of arrow (0.8 shaft, 0.2 head) at f_max; a thruster without a column (a run
        commanding generalised forces, no thrusters) is off."""
        A = np.asarray(thrust, float)
        A = A.reshape(len(A), -1) if A.ndim == 2 else A.reshape(1, -1)
        m = min(A.shape[1], len(self._arrow_parts))          # as zip: the thrusters of both
        F = np.zeros((len(A), len(self._arrow_parts)))
        F[:, :m] = A[:, :m]
        on = np.abs(F) > 1e-6
        state = np.where(on, np.where(F > 0, 1, 2), 0)
        variant = state @ (3 ** np.arange(F.shape[1]))
        n = np.where(on, np.abs(F) / self.f_max, 0.0)
        return variant, np.stack((0.8 * n, 0.2 * n), axis=2).reshape(len(F), -1)

    def update(self, stamp: bytes, thrust) -> bytes:
        """The SceneUpdate of the thrusts now (N): ``_arrows`` of one row, on floats."""
        variant, lengths, f_max = 0, [], self.f_max
        m = len(self._arrow_parts)
        for i, fi in enumerate(np.asarray(thrust, float).reshape(-1).tolist()[:m]):
            on = abs(fi) > 1e-6
            n = abs(fi) / f_max if on else 0.0
            variant += (0 if not on else 1 if fi > 0 else 2) * 3 ** i
            lengths += (0.8 * n, 0.2 * n)
        return self._encode(stamp, lengths, variant)

    def updates(self, t, thrust) -> list[bytes]:
        """``update`` of each row of thrust (n, thrusters) at the times t (s), bit for bit
        (``pb.pack_rows``)."""
        variant, lengths = self._arrows(thrust)
        return pb.pack_rows(self._encode, t, lengths, variant)


class Geodetic:
    """NED (m) -> latitude / longitude (deg), altitude (m, origin.alt - depth) about the
    origin: ``auv.vehicle.geo.ned_to_geodetic`` (WGS-84, pymap3d) at a reference point,
    linear about it (its Jacobian by central differences), the reference moved to the
    vehicle whenever it is more than ``radius`` m away. Within 100 m of the reference the
    second-order terms are below 2 mm; one pymap3d evaluation costs ~1 ms, the linear map
    ~1 us."""

    def __init__(self, origin: Origin, radius: float = 100.0) -> None:
        self.origin = origin
        self.radius = radius
        self._ref: tuple[float, float] | None = None

    def _centre(self, n: float, e: float) -> None:
        h = 10.0
        lat, lon, _ = ned_to_geodetic(np.array([n, n + h, n - h, n, n]),
                                      np.array([e, e, e, e + h, e - h]), np.zeros(5), self.origin)
        self._ref = (n, e)
        self._ll = (float(lat[0]), float(lon[0]))
        self._J = ((lat[1] - lat[2]) / (2 * h), (lat[3] - lat[4]) / (2 * h),
                   (lon[1] - lon[2]) / (2 * h), (lon[3] - lon[4]) / (2 * h))

    def __call__(self, position) -> tuple[float, float, float]:
        n, e, d = np.asarray(position, float).tolist()
        ref = self._ref
        if ref is None or abs(n - ref[0]) + abs(e - ref[1]) > self.radius:
            self._centre(n, e)
            ref = self._ref
        dn, de = n - ref[0], e - ref[1]
        a, b, c, g = self._J
        return (self._ll[0] + a * dn + b * de, self._ll[1] + c * dn + g * de,
                self.origin.alt - d)

    def many(self, position) -> np.ndarray:
        """(n, 3) latitude, longitude, altitude of NED positions (n, 3): a call per row in
        order, the same floats, the linear map applied to the rows about each reference."""
        P = np.asarray(position, float).reshape(-1, 3)
        out = np.empty_like(P)
        i, n = 0, len(P)
        while i < n:
            ref = self._ref
            if ref is None or abs(P[i, 0] - ref[0]) + abs(P[i, 1] - ref[1]) > self.radius:
                self._centre(float(P[i, 0]), float(P[i, 1]))
                ref = self._ref
            far = np.abs(P[i:, 0] - ref[0]) + np.abs(P[i:, 1] - ref[1]) > self.radius
            j = i + int(np.argmax(far)) if far.any() else n
            dn, de = P[i:j, 0] - ref[0], P[i:j, 1] - ref[1]
            a, b, c, g = self._J
            out[i:j, 0] = self._ll[0] + a * dn + b * de
            out[i:j, 1] = self._ll[1] + c * dn + g * de
            out[i:j, 2] = self.origin.alt - P[i:j, 2]
            i = j
        return out


def _fix(stamp: bytes, v: list[float], _variant: int = 0) -> bytes:
    return pb.location_fix(stamp, FRAME_BODY, v[0], v[1], v[2])


def location_fix(stamp: bytes, geo: Geodetic, position) -> bytes:
    """A LocationFix of a NED position."""
    return _fix(stamp, geo(position))


def location_fixes(t, geo: Geodetic, position) -> list[bytes]:
    """``location_fix`` of each row of position (n, 3) at the times t (s), in order (the
    reference moves as it would row by row), bit for bit (``pb.pack_rows``)."""
    return pb.pack_rows(_fix, t, geo.many(position))


def mission_geojson(ned: np.ndarray, origin: Origin | None) -> GeoJson:
    """Waypoints (m NED) as a GeoJSON LineString and points (lon, lat order)."""
    if origin is None or not len(ned):
        return GeoJson(geojson=json.dumps({"type": "FeatureCollection", "features": []}))
    lat, lon, _ = ned_to_geodetic(ned[:, 0], ned[:, 1], ned[:, 2], origin)
    coords = [[float(a), float(b)] for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat))]
    feats = [{"type": "Feature", "properties": {"name": "mission"},
              "geometry": {"type": "LineString", "coordinates": coords}}]
    feats += [{"type": "Feature", "properties": {"name": f"wp {i}"},
               "geometry": {"type": "Point", "coordinates": c}} for i, c in enumerate(coords)]
    return GeoJson(geojson=json.dumps({"type": "FeatureCollection", "features": feats}))


def log_message(t: float, message: str, level: str, name: str) -> Log:
    t = max(t, 0.0)
    sec = int(t)
    stamp = Timestamp(sec=sec, nsec=min(int((t - sec) * 1e9 + 0.5), 999_999_999))
    return Log(timestamp=stamp, level=_LEVELS.get(level, LogLevel.Info), message=message,
               name=name, file="", line=0)
