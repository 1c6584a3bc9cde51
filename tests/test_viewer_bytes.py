"""The viewer topics' protobuf bytes (``auv.record.pb`` via ``auv.record.view``) are exactly
what the Foxglove SDK encodes for the same messages built from its own classes."""
from __future__ import annotations

import math

import numpy as np
import pytest
from foxglove.messages import (ArrowPrimitive, Color, CylinderPrimitive, FrameTransform,
                               FrameTransforms, LocationFix, Pose, PoseInFrame, Quaternion,
                               SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3)

from auv.record import pb, view
from auv.record.recorder import VehicleGeometry
from auv.record.topics import FRAME_BODY, FRAME_NED, FRAME_WORLD
from auv.vehicle.mission import Origin

RNG = np.random.default_rng(17)


def values(n: int) -> list[np.ndarray]:
    """Random rows with zeros, -0.0, large and tiny values mixed in (proto3 leaves 0 out)."""
    rows = []
    for _ in range(n):
        v = RNG.normal(size=7) * 10.0 ** RNG.integers(-8, 6)
        v[RNG.random(7) < 0.3] = 0.0
        v[RNG.random(7) < 0.1] = -0.0
        rows.append(v)
    return rows


def sdk_stamp(t: float) -> Timestamp:
    t = max(t, 0.0)
    sec = int(t)
    return Timestamp(sec=sec, nsec=min(int((t - sec) * 1e9 + 0.5), 999_999_999))


TIMES = [0.0, -1.0, 1e-9, 0.02, 1.0, 59.999999999, 123.456789, 4.0e5, 2.0 ** 31 + 0.5]


@pytest.mark.parametrize("t", TIMES)
def test_pose_in_frame_and_transforms_are_the_sdks_bytes(t):
    for v in values(20):
        p, q = v[:3], v[3:7]
        mine = view.pose(p, q)
        pos = Vector3(x=p[0], y=p[1], z=p[2])
        rot = Quaternion(x=q[1], y=q[2], z=q[3], w=q[0])
        want = PoseInFrame(timestamp=sdk_stamp(t), frame_id=FRAME_NED,
                           pose=Pose(position=pos, orientation=rot)).encode()
        assert view.pose_in_frame(view.timestamp(t), mine) == want
        want_tf = FrameTransforms(transforms=[
            FrameTransform(timestamp=sdk_stamp(t), parent_frame_id=FRAME_WORLD,
                           child_frame_id=FRAME_NED, translation=Vector3(x=0.0, y=0.0, z=0.0),
                           rotation=Quaternion(x=1.0, y=0.0, z=0.0, w=0.0)),
            FrameTransform(timestamp=sdk_stamp(t), parent_frame_id=FRAME_NED,
                           child_frame_id=FRAME_BODY, translation=pos, rotation=rot)]).encode()
        assert view.transforms(view.timestamp(t), mine) == want_tf


def test_the_scene_is_the_sdks_bytes():
    """Hull capsule and one arrow per thruster; off thrusters (|f| <= 1e-6, NaN) drawn none."""
    pos = RNG.normal(size=(4, 3))
    dirs = RNG.normal(size=(4, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs[0] = [-1.0, 0.0, 0.0]                          # the half-turn case
    veh = VehicleGeometry(1.6, 0.22, pos, dirs, 12.0)
    scene = view.Scene(veh)
    L, d = veh.length, veh.diameter
    body = L - d

    def q_of(r: bytes) -> Quaternion:       # the arrow rotation the view computes, as SDK object
        x = [0.0, 0.0, 0.0, 0.0]
        i = 0
        while i < len(r):
            f = r[i] >> 3
            x[f - 1] = float(np.frombuffer(r[i + 1:i + 9], "<f8")[0])
            i += 9
        return Quaternion(x=x[0], y=x[1], z=x[2], w=x[3])

    rot = [(q_of(view._arrow_rotation(dn)), q_of(view._arrow_rotation(-dn))) for dn in dirs]
    hull = Color(r=0.95, g=0.75, b=0.1, a=1.0)
    cyl = CylinderPrimitive(pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0),
                                      orientation=Quaternion(x=0.0, y=math.sqrt(0.5), z=0.0,
                                                             w=math.sqrt(0.5))),
                            size=Vector3(x=d, y=d, z=body), bottom_scale=1.0, top_scale=1.0,
                            color=hull)
    sph = [SpherePrimitive(pose=Pose(position=Vector3(x=s * body / 2, y=0.0, z=0.0),
                                     orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                           size=Vector3(x=d, y=d, z=d), color=hull) for s in (1.0, -1.0)]
    for k in range(40):
        thrust = RNG.normal(0.0, 6.0, 4)
        thrust[RNG.random(4) < 0.25] = 0.0
        if k == 3:
            thrust[1] = math.nan
        arrows = []
        for i, f in enumerate(thrust):
            if not abs(f) > 1e-6:
                continue
            n = abs(f) / veh.f_max
            at = Vector3(x=pos[i, 0], y=pos[i, 1], z=pos[i, 2])
            arrows.append(ArrowPrimitive(
                pose=Pose(position=at, orientation=rot[i][0] if f > 0 else rot[i][1]),
                shaft_length=0.8 * n, shaft_diameter=0.02, head_length=0.2 * n,
                head_diameter=0.05,
                color=Color(r=0.1, g=0.6, b=1.0, a=0.9) if f > 0 else Color(r=1.0, g=0.3, b=0.2, a=0.9)))
        t = 0.1 * k
        want = SceneUpdate(entities=[SceneEntity(
            timestamp=sdk_stamp(t), frame_id=FRAME_BODY, id="vehicle", frame_locked=True,
            cylinders=[cyl], spheres=sph, arrows=arrows)]).encode()
        assert scene.update(view.timestamp(t), thrust) == want, k


def test_the_location_fix_is_the_sdks_bytes():
    geo = view.Geodetic(Origin(41.178, -8.598, 0.0))
    for k, v in enumerate(values(30)):
        p = v[:3] * 1e-3
        lat, lon, alt = geo(p)
        want = LocationFix(timestamp=sdk_stamp(k * 0.1), frame_id=FRAME_BODY, latitude=lat,
                           longitude=lon, altitude=alt).encode()
        assert view.location_fix(view.timestamp(k * 0.1), geo, p) == want


def test_varints_and_defaults():
    assert pb.varint(0) == b"\x00" and pb.varint(300) == b"\xac\x02"
    assert pb.double(1, 0.0) == b"" and pb.double(1, -0.0) == b""
    assert pb.double(1, math.nan) != b""
    assert pb.string(2, "") == b"" and pb.uint(1, 0) == b""
    assert pb.sub(3, b"") == b"\x1a\x00"                # a present empty sub-message


def test_pose_of_euler_angles_is_the_kinematics_quaternion():
    from auv.vehicle.kinematics import quat_from_euler
    for v in values(50):
        eta = np.r_[v[:3], np.remainder(v[3:6], 2 * np.pi) - np.pi]
        assert view.pose_euler(eta.tolist()) == view.pose(eta[:3], quat_from_euler(eta[3:]))


def test_vectorised_poses_equal_the_per_row_ones():
    E = np.array([np.r_[v[:3], np.remainder(v[3:6], 2 * np.pi) - np.pi] for v in values(200)])

    def doubles(b: bytes) -> list[float]:
        return [float(np.frombuffer(b[i + 1:i + 9], "<f8")[0]) for i in range(0, len(b), 9)]

    for (p, q), e in zip(view.poses_euler(E), E):
        p1, q1 = view.pose_euler(e.tolist())
        assert p == p1
        assert np.allclose(doubles(q), doubles(q1), rtol=1e-15, atol=1e-16)
