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

    V = view.euler_pose_values(E)
    for v, e in zip(V, E):
        p1, q1 = view.pose_euler(e.tolist())
        assert pb.vector3(*v[:3]) == p1
        assert np.allclose(doubles(pb.quaternion(*v[3:])), doubles(q1), rtol=1e-15, atol=1e-16)


# times whose Timestamp takes every byte length: 0 (both fields left out), whole seconds
# (nsec left out), under 1 s (sec left out), 1, 2 and 5-byte varints, and past 2**31
ROW_TIMES = np.r_[0.0, -1.0, 1e-9, 1e-7, 0.5, 1.0, 127.0, 128.0, 16384.25, 2.0 ** 31 + 0.5,
                  np.sort(RNG.uniform(0.0, 3000.0, 150)), np.arange(0.0, 20.0, 0.1)]


def test_many_poses_and_transforms_are_the_per_row_bytes():
    """``pb.pack_rows``: each row's bytes are the per-row encoder's (itself the SDK's), with
    values left out at 0 and -0.0, NaN, and every Timestamp length."""
    n = len(ROW_TIMES)
    V = np.array([values(1)[0] for _ in range(n)])
    V[7, 2] = math.nan
    V[9] = 0.0
    many_pif = view.poses_in_frame(ROW_TIMES, V)
    many_tf = view.transforms_rows(ROW_TIMES, V)
    assert len(many_pif) == len(many_tf) == n
    for t, v, a, b in zip(ROW_TIMES.tolist(), V, many_pif, many_tf):
        p = (pb.vector3(*v[:3].tolist()), pb.quaternion(*v[3:].tolist()))
        assert a == view.pose_in_frame(view.timestamp(t), p)
        assert b == view.transforms(view.timestamp(t), p)
    P, Q = RNG.normal(size=(5, 3)), RNG.normal(size=(5, 4))
    assert view.poses_in_frame([1.0] * 5, view.pose_values(P, Q)) == [
        view.pose_in_frame(view.timestamp(1.0), view.pose(p, q)) for p, q in zip(P, Q)]
    assert view.poses_in_frame([], np.zeros((0, 7))) == []


def test_many_scenes_are_the_per_row_bytes():
    veh = VehicleGeometry(1.6, 0.22, RNG.normal(size=(4, 3)), np.tile([1.0, 0.0, 0.0], (4, 1)), 12.0)
    scene = view.Scene(veh)
    F = RNG.normal(0.0, 6.0, (len(ROW_TIMES), 4))
    F[RNG.random(F.shape) < 0.25] = 0.0
    F[3, 1], F[4, 2], F[5] = math.nan, 1e-7, -1e-5         # NaN and tiny: no arrow
    for t, f, b in zip(ROW_TIMES.tolist(), F, scene.updates(ROW_TIMES, F)):
        assert b == scene.update(view.timestamp(t), f)
    # thrust columns other than the hull's thrusters (a generalised-force run has none): the
    # thrusters of both are drawn, as zip pairs them
    for cols in (0, 2, 6):
        H = RNG.normal(0.0, 6.0, (30, cols))
        for t, f, b in zip(ROW_TIMES[:30].tolist(), H, scene.updates(ROW_TIMES[:30], H)):
            assert b == scene.update(view.timestamp(t), f)
    assert scene.updates(ROW_TIMES[:3], np.zeros((3, 0)))[0] == scene.update(view.timestamp(0.0), [])
    # steady thrust (every thruster pushing, one pulling): few shapes, each a template
    G = np.abs(F) + 0.5
    G[:, 2] *= -1.0
    for t, f, b in zip(ROW_TIMES.tolist(), G, scene.updates(ROW_TIMES, G)):
        assert b == scene.update(view.timestamp(t), f)


def test_many_location_fixes_are_the_per_row_bytes_as_the_reference_moves():
    """``Geodetic.many`` moves its reference where calling it row by row would (a track of
    2 km, the reference every 100 m), and gives the same floats."""
    P = np.cumsum(RNG.normal(0.0, 15.0, (len(ROW_TIMES), 3)), axis=0)
    P[11] = math.nan                                      # a NaN row moves nothing
    one, many = view.Geodetic(Origin(41.178, -8.598, 0.0)), view.Geodetic(Origin(41.178, -8.598, 0.0))
    fixes = view.location_fixes(ROW_TIMES, many, P)
    for t, p, b in zip(ROW_TIMES.tolist(), P, fixes):
        assert b == view.location_fix(view.timestamp(t), one, p)
    assert one._ref == many._ref


def test_pack_rows_refuses_an_encoder_that_changes_its_values():
    """(On a shape of many rows: the rows of a rare shape are encoded one by one.)"""
    with pytest.raises(ValueError, match="one double"):
        pb.pack_rows(lambda st, v, _: pb.double(1, 2.0 * v[0]) + pb.sub(2, st), [1.0] * 50,
                     [[3.0]] * 50)


def test_view_rows_are_the_per_call_rule():
    """``view_indices`` (a search per view row) draws at the rows the per-call rule does:
    each row at or after the next view time, the grid restarted after a gap."""
    from auv.record.recorder import _next, view_indices

    def per_row(t, rate):
        dt, nxt, out = 1.0 / rate, -math.inf, []
        for i, ti in enumerate(t):
            if ti >= nxt:
                nxt = _next(nxt, ti, dt)
                out.append(i)
        return out

    for k in range(50):
        t = np.cumsum(RNG.choice([0.0, 0.005, 0.02, 0.1, 0.35], size=400))
        for rate in (10.0, 3.3, 50.0, 200.0):
            assert view_indices(t, rate) == per_row(t.tolist(), rate), (k, rate)
    assert view_indices(np.arange(0.0, 10.0, 0.005), 0.0) == []
