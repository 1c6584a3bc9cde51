"""The real autopilot process served over MAVLink (UDP on loopback) against the real plant
process over zenoh, driven the way a ground station does: heartbeat, pre-arm refusal, arm,
modes by ArduSub number, mission upload, AUTO, items reached, station keeping at the end."""
from __future__ import annotations

import socket
import time
from contextlib import contextmanager

import numpy as np
import pytest
from pymavlink import mavutil

from tests.test_hil import Stack
from auv.vehicle.geo import ned_to_geodetic
from auv.vehicle.mission import Origin

ORIGIN = Origin(41.178, -8.598, 0.0)
ML = mavutil.mavlink


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait(conn, kind: str, cond=lambda m: True, timeout: float = 10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=kind, blocking=True, timeout=0.2)
        if m is not None and cond(m):
            return m
    raise AssertionError(f"no {kind} matching the condition within {timeout:g} s")


def command(conn, cmd: int, *params: float, timeout: float = 5.0) -> int:
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    return wait(conn, "COMMAND_ACK", lambda m: m.command == cmd, timeout).result


def upload(conn, pts_ned: list[list[float]], speed: float = 1.0) -> int:
    items = []
    for i, (n, e, d) in enumerate(pts_ned):
        lat, lon, alt = ned_to_geodetic(n, e, d, ORIGIN)
        items.append((i, ML.MAV_CMD_NAV_WAYPOINT, lat, lon, alt))
    conn.mav.mission_count_send(1, 1, len(items), 0)
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline:
        m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                            blocking=True, timeout=0.5)
        if m is None:
            continue
        if m.get_type() == "MISSION_ACK":
            return m.type
        seq, cmd, lat, lon, alt = items[m.seq]
        conn.mav.mission_item_int_send(1, 1, seq, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1,
                                       0, 2.0, 0, float("nan"), int(round(lat * 1e7)),
                                       int(round(lon * 1e7)), alt, 0)
    raise AssertionError("no MISSION_ACK")


@contextmanager
def mavlink_stack(tmp_path, origin: Origin = ORIGIN, speedup: float | None = None):
    """The real plant and autopilot processes (lockstep, 900 s of simulation; at most
    ``speedup`` x real time when given), MAVLink on a free loopback port: yields (Stack, port)
    once the autopilot serves; stops both by PID."""
    port = free_udp_port()
    over = {"duration": 900.0, "reference": {"t_ramp": 10.0}, "initial": {"position": [0, 0, 5]},
            "observer": {"initial_error": {"position": [0, 0, 0]}}}
    st = Stack(tmp_path, over, clock="lockstep",
               extra_plant=["--speedup", f"{speedup:g}"] if speedup else [],
               extra_ap=["--mavlink", f"udpin:127.0.0.1:{port}", "--origin",
                         f"{origin.lat},{origin.lon},0"])
    try:
        assert st.wait_log("autopilot", "MAVLink on udp", 90.0), st.log("autopilot")
        yield st, port
    finally:
        st.close()


@pytest.fixture
def vehicle(tmp_path):
    with mavlink_stack(tmp_path) as (st, port):
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                          source_component=190, dialect="common")
        try:
            conn.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            yield st, conn
        finally:
            conn.close()


def test_the_autopilot_process_flies_a_mission_uploaded_over_mavlink(vehicle):
    st, conn = vehicle
    hb = wait(conn, "HEARTBEAT", lambda m: m.get_srcSystem() == 1, 90)   # a cold numba cache
    assert hb.type == ML.MAV_TYPE_SUBMARINE and hb.autopilot == ML.MAV_AUTOPILOT_GENERIC
    assert not hb.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED
    wait(conn, "STATUSTEXT", lambda m: "underactuated_pch" in m.text, 10)      # what runs
    # disarmed: the thrusters are idle while the observer runs
    att = wait(conn, "ATTITUDE", timeout=5)
    assert np.isfinite(att.yaw)
    assert upload(conn, [[20.0, 0.0, 5.0], [20.0, 20.0, 8.0]]) == ML.MAV_MISSION_ACCEPTED
    assert command(conn, ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3) == ML.MAV_RESULT_ACCEPTED
    wait(conn, "HEARTBEAT", lambda m: m.get_srcSystem() == 1 and m.custom_mode == 3, 10)   # AUTO
    deadline = time.monotonic() + 30
    while command(conn, ML.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ML.MAV_RESULT_ACCEPTED:
        assert time.monotonic() < deadline, "arming refused for 30 s"
        time.sleep(0.5)
        conn.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    # the position at 50 Hz of wall time: lockstep runs tens of times faster than real time,
    # and at the default 5 Hz the vehicle moves metres between two reports
    assert command(conn, ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                   20_000) == ML.MAV_RESULT_ACCEPTED
    got, pos = set(), None
    deadline = time.monotonic() + 120
    while got != {0, 1} and time.monotonic() < deadline:
        conn.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        m = conn.recv_match(type=["MISSION_ITEM_REACHED", "LOCAL_POSITION_NED"], blocking=True,
                            timeout=0.5)
        if m is None:
            continue
        if m.get_type() == "LOCAL_POSITION_NED":
            pos = m                                   # the last report before the item reached
        else:
            got.add(m.seq)
    assert got == {0, 1}, got
    # where it was when it said the last item was reached (it then heads home)
    assert pos is not None
    assert np.hypot(pos.x - 20.0, pos.y - 20.0) < 6.0 and abs(pos.z - 8.0) < 1.5, (pos.x, pos.y, pos.z)


def test_ground_station_parameters_reach_the_law_and_the_observer_at_the_next_tick():
    """PARAM_SET of UPCH_Q_POS / FUSE_GATE changes the running law (eq 5.13) and the fused
    observer's gate when the bridge applies the changes (before the tick)."""
    import numpy as np

    from autopilot.core import MemoryLog
    from autopilot.factory import build_autopilot, launch_pose
    from autopilot.process.mavlink.bridge import MavlinkBridge
    from autopilot.process.mavlink.vehicle import MavlinkConfig, MavlinkVehicle
    from auv.scenario import load_scenario
    from tests.conftest import ROOT
    from auv.vehicle.mission import Origin
    sc = load_scenario(ROOT / "configs" / "scenarios" / "ch6_fused_1hz.yaml")
    ap = build_autopilot(sc, MemoryLog())
    with MavlinkVehicle(MavlinkConfig(Origin(41.0, -8.0), url="udpin:127.0.0.1:0"),
                        MavlinkBridge.params()) as mav:
        br = MavlinkBridge(ap, mav, Origin(41.0, -8.0), launch_pose(sc)[0][:3])
        assert ap.ctrl.inner.Q_hat[0, 0] == 5.0 and ap.observer.k.gate_chi2 == pytest.approx(13.8)
        assert mav.params.set("UPCH_Q_POS", 8.0) and mav.params.set("FUSE_GATE", 20.0)
        assert ap.ctrl.inner.Q_hat[0, 0] == 5.0                        # not before the tick
        br.before_step(0.0)
        assert np.allclose(np.diag(ap.ctrl.inner.Q_hat), [8.0] * 3 + [50.0] * 3)
        assert ap.observer.k.gate_chi2 == pytest.approx(20.0)
        assert not mav.params.set("FUSE_GATE", 1e6)                     # out of range: refused


def test_ground_station_stiffness_reaches_the_bounded_law_too():
    """UPCH_Q_POS / UPCH_Q_ANG change the bounded form's q (its small-error law) while the
    bounds on the forces stay those of the thrusters."""
    import numpy as np

    from autopilot.control.underactuated_bounded import BoundedUnderactuatedPCH
    from autopilot.core import MemoryLog
    from autopilot.factory import build_autopilot, launch_pose
    from autopilot.process.mavlink.bridge import MavlinkBridge
    from autopilot.process.mavlink.vehicle import MavlinkConfig, MavlinkVehicle
    from auv.scenario import load_scenario
    from tests.conftest import ROOT
    from auv.vehicle.mission import Origin
    sc = load_scenario(ROOT / "configs" / "scenarios" / "ch6_fused_1hz.yaml",
                       {"controller": {"form": "bounded"}})
    ap = build_autopilot(sc, MemoryLog())
    law = ap.ctrl.inner
    assert isinstance(law, BoundedUnderactuatedPCH)
    bound_yaw = law.k.q_ang * law.k_ang[2]                        # N m, the heading gradient's bound
    with MavlinkVehicle(MavlinkConfig(Origin(41.0, -8.0), url="udpin:127.0.0.1:0"),
                        MavlinkBridge.params()) as mav:
        br = MavlinkBridge(ap, mav, Origin(41.0, -8.0), launch_pose(sc)[0][:3])
        assert mav.params.set("UPCH_Q_ANG", 80.0)
        br.before_step(0.0)
    assert law.k.q_ang == 80.0 and law.k.q_pos == 5.0
    assert law.k.q_ang * law.k_ang[2] == pytest.approx(bound_yaw)  # same force bound
    g = law.grad_V(np.array([0, 0, 0, 0, 0, 1e-3]))
    assert g[5] == pytest.approx(80.0 * 1e-3, rel=1e-4)            # the new small-error stiffness
