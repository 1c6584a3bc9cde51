"""QGroundControl connects to the real vehicle: plant + autopilot processes (lockstep, zenoh on
loopback) flying the field scenario (INS, depth, beacon, surface GNSS, battery monitor), and
``tests/qgc_emulation.py`` doing QGC's connect sequence with QGC's order, timeouts and
retries (the QGC files it follows are named there). Each step is asserted, then what QGC's
views read unasked: home, GPS, battery, health, modes.
"""
from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import pytest

from autopilot.process.mavlink.vehicle import CAPABILITIES
from tests.qgc_emulation import LINK_LOST, QgcEmulator
from tests.test_autopilot_mavlink import free_udp_port
from tests.test_hil import Stack
from tests.test_autopilot_process_mavlink import SPEEDUP

D = QgcEmulator.__init__.__globals__["D"]
FIELD = Path(__file__).resolve().parents[1] / "configs" / "scenarios" / "field.yaml"
ORIGIN_ARG = "41.185,-8.705,0"


@pytest.fixture(scope="module")
def field(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("qgc")
    port = free_udp_port()
    st = Stack(tmp, {"duration": 1800.0}, clock="lockstep", scenario=FIELD,
               extra_plant=["--speedup", f"{SPEEDUP:g}"],     # (see start_stack)
               extra_ap=["--mavlink", f"udpin:127.0.0.1:{port}", "--origin", ORIGIN_ARG])
    try:
        assert st.wait_log("autopilot", "MAVLink on udp", 90.0), st.log("autopilot")
        yield st, port
    finally:
        st.close()


@pytest.fixture(scope="module")
def qgc(field):
    st, port = field
    q = QgcEmulator(port)
    try:
        r = q.connect(detect_timeout=30.0)
        print()
        for s in r.steps:
            print(f"  {s.name:22s} {'ok' if s.ok else 'FAILED':6s} {s.seconds:6.2f} s  {s.detail}")
        yield q, r
    finally:
        q.close()


def test_every_step_of_the_connect_sequence(qgc):
    q, r = qgc
    names = [s.name for s in r.steps]
    assert names == ["heartbeat", "autopilot_version", "protocol_version", "standard_modes",
                     "component_information", "parameters", "mission"]
    bad = [s for s in r.steps if not s.ok]
    assert not bad, bad
    # no step needed QGC's retries, and nothing waited out a timeout
    assert all(s.seconds < 3.0 for s in r.steps if s.name != "heartbeat"), r.steps
    assert r.max_gap < LINK_LOST                          # QGC never saw the link drop


def test_identity_and_protocol(qgc):
    q, r = qgc
    hb = r.heartbeat
    assert (hb.type, hb.autopilot) == (D.MAV_TYPE_SUBMARINE, D.MAV_AUTOPILOT_GENERIC)
    assert hb.base_mode & D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED    # QGC looks the name up
    assert r.first_frame_v2                               # QGC 5.0 picks MAVLink 2 from it
    v = r.version
    assert v.flight_sw_version == 0x010000FF              # 1.0.0 official
    assert v.capabilities == CAPABILITIES
    assert not v.capabilities & (D.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                                 | D.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)   # QGC won't ask
    assert (r.protocol.version, r.protocol.max_version) == (200, 200)


def test_mode_names_for_qgc(qgc):
    q, r = qgc
    names = {m.custom_mode: m.mode_name for m in r.modes}
    assert len(names) == len(r.modes) == 7                # unique custom modes
    assert names[r.heartbeat.custom_mode] == "MANUAL"      # shown instead of "Custom:0x13"
    std = {m.mode_name: m.standard_mode for m in r.modes}
    assert std["AUTO"] == D.MAV_STANDARD_MODE_MISSION
    assert std["SURFACE"] == D.MAV_STANDARD_MODE_SAFE_RECOVERY


def test_parameters_and_mission_download(qgc, field):
    q, r = qgc
    assert r.param_count >= 12 and len(r.params) == r.param_count
    assert {"FS_GCS_TIMEOUT", "WPNAV_SPEED", "FS_BATT_CRT_ACT", "BATT_CAPACITY"} <= set(r.params)
    assert all(m.param_type == D.MAV_PARAM_TYPE_REAL32 for m in r.params.values())
    assert r.mission_count == 0


def test_what_the_fly_view_reads_unasked(qgc):
    q, r = qgc
    # launched half immersed, the vehicle dips and settles afloat in ~20 s of simulated time;
    # the receiver fixes 5 s after the antenna is up for good: wait for that first fix
    assert q.wait("GPS_RAW_INT", 60.0, lambda m: m.fix_type == D.GPS_FIX_TYPE_3D_FIX)
    q.soak(7.0)
    seen, n = r.seen, r.counts
    # home marker: HOME_POSITION unrequested, at the launch point
    hp = seen["HOME_POSITION"]
    assert (hp.latitude, hp.longitude) == (411850000, -87050000)
    # position: GLOBAL_POSITION_INT valid, so no "No GPS Lock" even with the GPS bit present
    gp = seen["GLOBAL_POSITION_INT"]
    assert gp.lat != 0 and gp.lon != 0
    assert abs(gp.lat - 411850000) < 2000 and abs(gp.lon + 87050000) < 3000   # ~20 m
    # the receiver is at the surface: a 3D fix, within its noise of the estimate (the fix may
    # lapse for a moment: 10 % dropout, and no fix if none came in the last 3 s; in lockstep a
    # wall second of the soak is several simulated ones)
    fixes = [m for m in r.soaked["GPS_RAW_INT"] if m.fix_type == D.GPS_FIX_TYPE_3D_FIX]
    assert len(fixes) >= 0.7 * len(r.soaked["GPS_RAW_INT"]) and len(fixes) >= 4
    g = fixes[-1]
    assert g.eph != 65535
    assert abs(g.lat - gp.lat) < 1000 and abs(g.lon - gp.lon) < 1400       # ~11 m
    # battery: BATTERY_STATUS with a charge state (QGC greys the icon at UNDEFINED)
    b = seen["BATTERY_STATUS"]
    assert b.charge_state == D.MAV_BATTERY_CHARGE_STATE_OK
    assert 20000 < b.voltages[0] < 30000 and 90 <= b.battery_remaining <= 100
    assert b.current_battery > 0
    # health: everything present is enabled and healthy (the main indicator is green)
    # (only the GPS bit may lapse with the fix)
    bad = [st.onboard_control_sensors_enabled & ~st.onboard_control_sensors_health
           for st in r.soaked["SYS_STATUS"]]
    assert sum(b == 0 for b in bad) >= 0.7 * len(bad), [hex(b) for b in bad]
    assert all(b & ~D.MAV_SYS_STATUS_SENSOR_GPS == 0 for b in bad), [hex(b) for b in bad]
    en = seen["SYS_STATUS"].onboard_control_sensors_enabled
    assert en & D.MAV_SYS_STATUS_SENSOR_GPS and en & D.MAV_SYS_STATUS_SENSOR_BATTERY
    # rates QGC relies on; the current mode's intention is one of the listed modes
    assert 5 <= n["HEARTBEAT"] <= 9
    assert seen["CURRENT_MODE"].intended_custom_mode in {m.custom_mode for m in r.modes}
    assert r.max_gap < LINK_LOST


def test_the_modes_monitor_makes_qgc_walk_the_list_again_with_the_same_result(qgc):
    q, r = qgc
    first = [(m.mode_index, m.custom_mode, m.mode_name) for m in r.modes]
    assert q.wait("AVAILABLE_MODES_MONITOR", 6.0) is not None
    assert q.standard_modes()
    assert [(m.mode_index, m.custom_mode, m.mode_name) for m in q.r.modes] == first
