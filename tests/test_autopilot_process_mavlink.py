"""The MAVLink vehicle side checked against the REAL autopilot process (plant + autopilot over
zenoh, lockstep clock, ``--mavlink udpin:127.0.0.1:PORT``), the way ArduPilot's autotest checks
a SITL vehicle: one behaviour per test, bounded ``wait_*`` helpers that say what was not seen.

One module-scoped stack serves the tests 1-9 (they run in file order and each leaves the vehicle
disarmed); signing gets its own small stack started with ``--mavlink-key``. Everything is on
loopback; every process is stopped by PID in the fixtures' teardown (``Stack.close``), also
when a test fails. Telemetry rates are per wall second (the vehicle side stamps with the
monotonic clock), not per simulated second.
"""
from __future__ import annotations

import math
import os
import random
import socket
import time
from pathlib import Path
from types import SimpleNamespace

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from autopilot.process.mavlink.vehicle import STREAMS, write_signing_key
from auv.scenario.missions import is_equal, read_plan, read_qgc_wpl, strip_home
from ground.station import GroundStation, quantize
from tests.test_autopilot_mavlink import free_udp_port
from tests.test_hil import Stack
from tests.test_mavlink_vehicle import Gcs, count_for, malformed_mavlink

MISSIONS = Path(__file__).resolve().parents[1] / "configs" / "missions"
ORIGIN_ARG = "41.185,-8.705,0"          # harbour_box's home: its items are near the vehicle
SUB_MODES = mavutil.mode_mapping_bynumber(mavutil.mavlink.MAV_TYPE_SUBMARINE)   # number -> name
BY_NAME = {name: num for num, name in SUB_MODES.items()}
ARM = mav.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mav.MAV_CMD_DO_SET_MODE
CUSTOM = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
REL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
WP = mav.MAV_CMD_NAV_WAYPOINT
NAN = math.nan
OVER = {"reference": {"t_ramp": 10.0}, "initial": {"position": [0, 0, 5]},
        "observer": {"initial_error": {"position": [0, 0, 0]}}}


# The MAVLink stacks run lockstep at most SPEEDUP x real time: their tests ask and wait in wall
# time (streams, acks, link loss), and a flat-out stack would burn two cores meanwhile (about
# 30x real time here: 1.3 CPU s per wall s) for simulated time no test looks at. This file's
# and test_signing.py's tests wait on the wall clock alone: at 2x they took the same wall time
# as at 5x for 24.7 CPU s instead of 32.4 (serial, /usr/bin/time). A stack whose tests also wait
# for the vehicle to fly (a mission, a linger, a second station's stream counts) keeps SPEEDUP:
# at 2x those took 20 % more wall time for 7 % less CPU.
SPEEDUP = 5.0
WALL_CLOCK_SPEEDUP = 2.0


def start_stack(tmp: Path, duration: float, extra: list[str] = (),
                speedup: float = SPEEDUP) -> tuple[Stack, int]:
    port = free_udp_port()
    st = Stack(tmp, {**OVER, "duration": duration}, clock="lockstep",
               extra_plant=["--speedup", f"{speedup:g}"],
               extra_ap=["--mavlink", f"udpin:127.0.0.1:{port}", "--origin", ORIGIN_ARG,
                         *extra])
    return st, port


def alive(st: Stack) -> None:
    for name, p in st.procs.items():
        assert p.poll() is None, f"{name} exited ({p.returncode}):\n{st.log(name)[-2000:]}"


def armed(hb) -> bool:
    return bool(hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


def arm_when_ready(g: Gcs, timeout: float = 30.0) -> None:
    """ARM until ACCEPTED (the pre-arm checks pass once the observer has converged)."""
    deadline = time.monotonic() + timeout
    while (r := g.command(ARM, 1)) != mav.MAV_RESULT_ACCEPTED:
        assert r == mav.MAV_RESULT_DENIED, f"ARM answered {r}"
        assert time.monotonic() < deadline, f"arming refused for {timeout:g} s"
        time.sleep(0.3)
    g.wait_heartbeat(armed, what="armed")


def disarm(g: Gcs) -> None:
    assert g.command(ARM, 0) == mav.MAV_RESULT_ACCEPTED
    g.wait_heartbeat(lambda m: not armed(m), what="disarmed")


def download_items(port: int) -> list:
    with GroundStation(f"udpout:127.0.0.1:{port}", sysid=254) as gs:
        gs.connect(10.0)
        return gs.download_mission()


@pytest.fixture(scope="module")
def sub(tmp_path_factory):
    """The shared stack; the first ARM is sent before the first tick (t = 0 in the vehicle's
    state), so the pre-arm refusal is deterministic and recorded here for test 3."""
    st, port = start_stack(tmp_path_factory.mktemp("sub"), 1800.0, speedup=WALL_CLOCK_SPEEDUP)
    g = None
    try:
        assert st.wait_log("autopilot", "MAVLink on udp", 90.0), st.log("autopilot")
        g = Gcs(port)                                          # its first HEARTBEAT
        g.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
        early = g.wait_msg("COMMAND_ACK", lambda m: m.command == ARM, timeout=90.0,
                           what="for the first ARM")
        try:
            text = g.wait_text("PreArm", timeout=3.0).text
        except AssertionError:
            text = None
        yield SimpleNamespace(st=st, port=port, g=g, early_ack=early.result, early_text=text)
    finally:
        if g is not None:
            g.close()
        st.close()


@pytest.fixture
def g(sub):
    alive(sub.st)
    sub.g.heartbeats = True
    sub.g.heartbeat()
    sub.g.drain()
    yield sub.g
    alive(sub.st)


# ---- 1. identity ----------------------------------------------------------------------------
def test_heartbeat_identity(g):
    hb = g.wait_heartbeat(lambda m: True, timeout=5.0)
    assert hb.type == mav.MAV_TYPE_SUBMARINE
    assert hb.autopilot == mav.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode & CUSTOM
    assert not armed(hb)
    assert hb.system_status == mav.MAV_STATE_STANDBY
    assert SUB_MODES[hb.custom_mode] == "MANUAL"                  # the initial mode
    assert hb.get_msgbuf()[0] == 0xFD                             # MAVLink 2 on the wire


# ---- 2. modes -------------------------------------------------------------------------------
def test_modes_by_number_by_name_and_set_mode(g):
    hb_id = mav.MAVLINK_MSG_ID_HEARTBEAT
    assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, hb_id, 100_000) == mav.MAV_RESULT_ACCEPTED
    try:
        for name in ("STABILIZE", "ALT_HOLD", "POSHOLD", "GUIDED", "SURFACE", "MANUAL"):
            num = BY_NAME[name]                                    # pymavlink's ArduSub table
            assert g.command(SET_MODE, CUSTOM, num) == mav.MAV_RESULT_ACCEPTED, name
            hb = g.wait_heartbeat(lambda m, n=num: m.custom_mode == n, what=f"in {name}")
            assert bool(hb.base_mode & mav.MAV_MODE_FLAG_GUIDED_ENABLED) == (name == "GUIDED")
            assert not armed(hb)
        for name in ("ACRO", "CIRCLE"):                            # ArduSub modes not flown
            assert g.command(SET_MODE, CUSTOM, BY_NAME[name]) == mav.MAV_RESULT_DENIED, name
        assert g.command(SET_MODE, CUSTOM, 3) == mav.MAV_RESULT_DENIED   # AUTO, no mission
        g.wait_text("AUTO needs a mission")
        assert g.command(SET_MODE, CUSTOM, 42) == mav.MAV_RESULT_DENIED  # unknown number
        g.wait_text("unknown mode 42")
        hb = g.wait_heartbeat(lambda m: True)
        assert SUB_MODES[hb.custom_mode] == "MANUAL"              # unchanged by the refusals
        g.drain()
        g.mav.set_mode_send(1, CUSTOM, BY_NAME["ALT_HOLD"])        # the SET_MODE message
        ack = g.wait_msg("COMMAND_ACK", lambda m: m.command == mav.MAVLINK_MSG_ID_SET_MODE)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        g.wait_heartbeat(lambda m: m.custom_mode == BY_NAME["ALT_HOLD"], what="in ALT_HOLD")
        g.mav.set_mode_send(1, CUSTOM, 42)
        ack = g.wait_msg("COMMAND_ACK", lambda m: m.command == mav.MAVLINK_MSG_ID_SET_MODE)
        assert ack.result == mav.MAV_RESULT_DENIED
        assert g.command(SET_MODE, CUSTOM, BY_NAME["MANUAL"]) == mav.MAV_RESULT_ACCEPTED
        hb = g.wait_heartbeat(lambda m: m.custom_mode == BY_NAME["MANUAL"], what="in MANUAL")
        assert not armed(hb)                                        # base_mode never arms
    finally:
        g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, hb_id, 0)


# ---- 3. arming ------------------------------------------------------------------------------
def test_prearm_refusal_then_arm_and_disarm(sub, g):
    assert sub.early_ack == mav.MAV_RESULT_DENIED, "armed before the observer converged"
    assert sub.early_text is not None and sub.early_text.startswith("PreArm: ")
    arm_when_ready(g)
    hb = g.wait_heartbeat(armed)
    assert hb.system_status == mav.MAV_STATE_ACTIVE
    disarm(g)
    hb = g.wait_heartbeat(lambda m: True)
    assert not armed(hb) and hb.system_status == mav.MAV_STATE_STANDBY
    assert g.command(ARM, 0) == mav.MAV_RESULT_ACCEPTED              # disarming twice is fine
    assert g.command(ARM, 7) == mav.MAV_RESULT_DENIED                # param1 neither 0 nor 1


# ---- 4. streams -----------------------------------------------------------------------------
def within(n: int, hz: float, w: float) -> bool:
    return abs(n - hz * w) <= max(1.5, 0.35 * hz * w)


def test_stream_default_rates_and_set_message_interval(g):
    W = 3.0
    counts, _ = count_for(g, W)
    for name in ("ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS", "HEARTBEAT"):
        hz = STREAMS[name][1]
        assert within(counts.get(name, 0), hz, W), f"{name}: {counts.get(name, 0)} in {W} s, want {hz} Hz"
    att = mav.MAVLINK_MSG_ID_ATTITUDE
    try:
        assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, att, 500_000) == mav.MAV_RESULT_ACCEPTED
        counts, _ = count_for(g, W)
        assert within(counts.get("ATTITUDE", 0), 2.0, W), counts.get("ATTITUDE", 0)
        assert within(counts.get("GLOBAL_POSITION_INT", 0), 5.0, W)      # others unchanged
        assert g.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, att) == mav.MAV_RESULT_ACCEPTED
        assert g.wait_msg("MESSAGE_INTERVAL", lambda m: m.message_id == att).interval_us == 500_000
        assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1) == mav.MAV_RESULT_ACCEPTED
        counts, _ = count_for(g, 1.5)
        assert counts.get("ATTITUDE", 0) == 0
        assert counts.get("GLOBAL_POSITION_INT", 0) >= 3
    finally:
        assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0) == mav.MAV_RESULT_ACCEPTED
    counts, _ = count_for(g, 2.0)
    assert within(counts.get("ATTITUDE", 0), 10.0, 2.0), counts.get("ATTITUDE", 0)
    assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == mav.MAV_RESULT_DENIED


# ---- 5. mission round trips -----------------------------------------------------------------
def test_mission_round_trip_from_waypoints_and_plan(sub, g):
    home, wpl = strip_home(read_qgc_wpl(MISSIONS / "harbour_box.waypoints"))
    assert home.command == WP and wpl[0].seq == 0 and wpl[0].command == mav.MAV_CMD_DO_CHANGE_SPEED
    _, plan = strip_home(read_plan(MISSIONS / "harbour_box.plan"))
    with GroundStation(f"udpout:127.0.0.1:{sub.port}", sysid=254) as gs:
        gs.connect(10.0)
        gs.upload_mission(wpl)
        got = gs.download_mission()
        assert [it.seq for it in got] == list(range(len(wpl)))      # numbered from 0, no home
        assert is_equal(got, [quantize(it) for it in wpl]), got
        gs.send(mav.MAVLink_mission_clear_all_message(1, 1, mav.MAV_MISSION_TYPE_MISSION))
        assert gs.wait_message("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
        assert gs.download_mission() == []
        gs.upload_mission(plan)
        got = gs.download_mission()
        assert is_equal(got, [quantize(it) for it in plan]), got
    # the vehicle flies it: AUTO is accepted now (a mission is loaded), then back to MANUAL
    assert g.command(SET_MODE, CUSTOM, 3) == mav.MAV_RESULT_ACCEPTED
    g.wait_heartbeat(lambda m: m.custom_mode == 3, what="in AUTO")
    assert g.command(SET_MODE, CUSTOM, BY_NAME["MANUAL"]) == mav.MAV_RESULT_ACCEPTED


# ---- 6. interrupted upload and invalid items ------------------------------------------------
def test_interrupted_upload_and_invalid_items_keep_the_old_mission(sub, g):
    old = download_items(sub.port)
    assert len(old) == 8                                           # harbour_box (test 5)
    good = (REL, WP, 0, 0, 0, NAN, int(41.1855e7), int(-8.7045e7), -3.0)
    g.drain()
    g.mav.mission_count_send(1, 1, 3, 0)
    g.wait_msg("MISSION_REQUEST_INT", lambda m: m.seq == 0)
    g.send_item(0, good)
    g.wait_msg("MISSION_REQUEST_INT", lambda m: m.seq == 1)
    t0 = time.monotonic()                          # silence: it asks again, then gives up
    g.wait_msg("MISSION_REQUEST_INT", lambda m: m.seq == 1, timeout=2.0, what="(a retry)")
    ack = g.wait_msg("MISSION_ACK", timeout=8.0)
    assert ack.type == mav.MAV_MISSION_OPERATION_CANCELLED
    assert 1.0 < time.monotonic() - t0 < 6.0
    g.wait_text("abandoned")
    assert is_equal(download_items(sub.port), old)
    cases = [
        ((REL, WP, 0, 0, 0, NAN, good[6], good[7], -500.0), mav.MAV_MISSION_INVALID_PARAM7),
        ((REL, WP, 0, 0, 0, NAN, good[6], good[7], 20.0), mav.MAV_MISSION_INVALID_PARAM7),
        ((REL, 999, 0, 0, 0, 0, *good[6:]), mav.MAV_MISSION_UNSUPPORTED),
        ((mav.MAV_FRAME_BODY_NED, WP, 0, 0, 0, 0, *good[6:]), mav.MAV_MISSION_UNSUPPORTED_FRAME),
        ((2, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 10.0, -1, 0, 0, 0, 0), mav.MAV_MISSION_INVALID_PARAM2),
    ]
    for bad, code in cases:
        assert g.upload([good, bad, good], timeout=5.0) == code, (bad, code)
        g.wait_text("mission refused")
    g.drain()
    g.mav.mission_count_send(1, 1, 501, 0)                         # more than max_items
    assert g.wait_msg("MISSION_ACK").type == mav.MAV_MISSION_NO_SPACE
    assert is_equal(download_items(sub.port), old)


# ---- 7. parameters --------------------------------------------------------------------------
def test_param_get_set_and_range(g):
    g.drain()
    g.mav.param_request_read_send(1, 1, b"WPNAV_SPEED", -1)
    assert g.wait_msg("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED").param_value == 1.0
    try:
        assert g.set_param("WPNAV_SPEED", 1.2).param_value == pytest.approx(1.2, abs=1e-6)
        g.drain()
        g.mav.param_request_read_send(1, 1, b"WPNAV_SPEED", -1)
        m = g.wait_msg("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED")
        assert m.param_value == pytest.approx(1.2, abs=1e-6)
        assert m.param_type == mav.MAV_PARAM_TYPE_REAL32
        assert g.set_param("WPNAV_SPEED", 10.0).param_value == pytest.approx(1.2, abs=1e-6)
        g.wait_text("refused")
        assert g.set_param("WPNAV_SPEED", 0.0).param_value == pytest.approx(1.2, abs=1e-6)
        assert g.set_param("FS_GCS_TIMEOUT", 0.1).param_value == 5.0    # below its minimum
    finally:
        g.set_param("WPNAV_SPEED", 1.0)


# ---- 8. failsafe: GCS link loss -------------------------------------------------------------
def test_failsafe_gcs_link_loss_surfaces(g):
    try:
        assert g.set_param("FS_GCS_TIMEOUT", 1.0).param_value == 1.0
        assert g.set_param("FS_GCS_ACT", 2.0).param_value == 2.0      # SURFACE (default: continue)
        assert g.command(SET_MODE, CUSTOM, BY_NAME["POSHOLD"]) == mav.MAV_RESULT_ACCEPTED
        g.wait_heartbeat(lambda m: m.custom_mode == BY_NAME["POSHOLD"], what="in POSHOLD")
        arm_when_ready(g)
        g.heartbeat()                             # the last one: then silent, still reading
        g.heartbeats = False
        t0 = time.monotonic()
        g.wait_text("Failsafe: GCS link lost: SURFACE", timeout=5.0)
        assert 0.9 < time.monotonic() - t0 < 4.0                   # FS_GCS_TIMEOUT = 1 s
        hb = g.wait_heartbeat(lambda m: m.custom_mode == 9, timeout=3.0, what="in SURFACE")
        assert armed(hb) and hb.system_status == mav.MAV_STATE_CRITICAL
        g.heartbeats = True
        g.heartbeat()
        g.wait_text("Failsafe cleared: GCS link lost")
        hb = g.wait_heartbeat(lambda m: m.system_status == mav.MAV_STATE_ACTIVE)
        assert hb.custom_mode == 9                                 # the mode stays SURFACE
    finally:
        g.heartbeats = True
        g.heartbeat()
        disarm(g)
        g.set_param("FS_GCS_TIMEOUT", 5.0)
        g.set_param("FS_GCS_ACT", 0.0)
        g.command(SET_MODE, CUSTOM, BY_NAME["MANUAL"])


# ---- 9. garbage on the port -----------------------------------------------------------------
def test_random_bytes_and_malformed_mavlink_do_not_stop_the_vehicle(sub, g):
    rnd = random.Random(20260)
    ok = mav.MAVLink_command_long_message(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(
        mav.MAVLink(None, 250, 190))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for i in range(400):
            data = malformed_mavlink(rnd, ok, i, lambda r: 1 << r.randrange(8))   # one bit flipped
            s.sendto(data, ("127.0.0.1", sub.port))
            if i % 50 == 49:
                time.sleep(0.02)
    finally:
        s.close()
    time.sleep(0.5)
    alive(sub.st)
    g.drain()
    hb = g.wait_heartbeat(lambda m: True, timeout=3.0)
    assert not armed(hb)                                    # no corrupted ARM got through
    st = g.wait_msg("SYS_STATUS")
    assert st.errors_comm >= 100, st.errors_comm            # counted as malformed
    assert g.command(SET_MODE, CUSTOM, BY_NAME["STABILIZE"]) == mav.MAV_RESULT_ACCEPTED
    g.wait_heartbeat(lambda m: m.custom_mode == BY_NAME["STABILIZE"], what="in STABILIZE")
    assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == \
        mav.MAV_RESULT_ACCEPTED
    g.wait_msg("AUTOPILOT_VERSION")
    assert g.command(SET_MODE, CUSTOM, BY_NAME["MANUAL"]) == mav.MAV_RESULT_ACCEPTED


# ---- 10. signing ----------------------------------------------------------------------------
@pytest.fixture
def signed_stack(tmp_path):
    key = write_signing_key(tmp_path / "mavlink.key")
    st, port = start_stack(tmp_path, 600.0, ["--mavlink-key", str(tmp_path / "mavlink.key")],
                           speedup=WALL_CLOCK_SPEEDUP)
    try:
        assert st.wait_log("autopilot", "MAVLink on udp", 90.0), st.log("autopilot")
        yield st, port, key
    finally:
        st.close()


def test_signing_unsigned_arm_refused_signed_accepted(signed_stack):
    st, port, key = signed_stack
    u = Gcs(port)                                           # no key: telemetry readable
    s = None
    try:
        hb = u.wait_heartbeat(lambda m: True, timeout=60.0)
        assert hb.get_msgbuf()[2] & mav.MAVLINK_IFLAG_SIGNED
        u.wait_msg("ATTITUDE", timeout=3.0)
        u.wait_msg("SYS_STATUS", lambda m: m.onboard_control_sensors_health
                   & mav.MAV_SYS_STATUS_PREARM_CHECK, timeout=30.0, what="with pre-arm passing")
        for _ in range(3):
            u.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
            assert u.no_msg("COMMAND_ACK", lambda m: m.command == ARM and
                            m.result == mav.MAV_RESULT_ACCEPTED, duration=0.5)
        hb = u.wait_heartbeat(lambda m: True)
        assert not armed(hb)
        sys_st = u.wait_msg("SYS_STATUS")
        assert sys_st.errors_count1 >= 3                     # signing_rejected
        s = Gcs(port, sysid=252, key=key)
        arm_when_ready(s, timeout=10.0)
        u.wait_heartbeat(armed, what="armed (seen unsigned)")
        disarm(s)
        alive(st)
    finally:
        u.close()
        if s is not None:
            s.close()
