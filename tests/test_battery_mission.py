"""The battery failsafe in a scripted mission, on the real processes (plant + autopilot over
zenoh, lockstep, field scenario: battery, battery monitor, surface GNSS): the mission's
``battery_drain`` events, applied by the plant, take the pack to its low level (warned, the
mission goes on) and then to its critical level (SURFACE); the vehicle rises and floats, and
the GNSS receiver, without a fix all the dive, gets one back at the surface. Everything the
test checks is what a ground station sees (MAVLink on loopback).
"""
from __future__ import annotations

import os
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from tests.test_autopilot_mavlink import free_udp_port
from tests.test_autopilot_process_mavlink import CUSTOM, SET_MODE, arm_when_ready
from tests.test_hil import Stack
from tests.test_mavlink_vehicle import Gcs
from auv.vehicle.geo import ned_to_geodetic
from auv.vehicle.mission import Origin

ROOT = Path(__file__).resolve().parents[1]
FIELD = ROOT / "configs" / "scenarios" / "field.yaml"
ORIGIN = Origin(41.185, -8.705, 0.0)
T_LOW, T_CRITICAL = 120.0, 140.0        # s of simulation time: the two drains (late enough
                                        # that the station has armed and set AUTO before the
                                        # first: the station's commands take wall time, which
                                        # lockstep turns into more simulation time the faster
                                        # it steps: 36 s passed before AUTO under two busy loops
                                        # when the drains were at 30 and 50 s, 67 s at 24x real
                                        # time when they were at 60 and 80 s; the 150 m leg at
                                        # 1 m/s is still being flown at 140 s)

MISSION = f"""
name: battery_drain
description: one long leg at 6 m; the battery is drained to its low, then its critical level
scenario: {FIELD}
origin: {{lat: {ORIGIN.lat}, lon: {ORIGIN.lon}, alt: 0.0}}
duration: 400.0
waypoints:
  - {{x: 150.0, y: 0.0, depth: 6.0, speed: 1.0}}
events:
  - {{t: {T_LOW}, type: battery_drain, fraction: 0.72}}      # about 27 % left: low (30 %)
  - {{t: {T_CRITICAL}, type: battery_drain, fraction: 0.15}}  # about 12 % left: critical (15 %)
"""


def item(n: float, e: float, depth: float) -> tuple:
    lat, lon, alt = ned_to_geodetic(n, e, depth, ORIGIN)
    return (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT, 0.0, 1.0, 0.0,
            float("nan"), int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), float(alt))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("battery")
    mission = tmp / "battery_drain.yaml"
    mission.write_text(MISSION)
    port = free_udp_port()
    st = Stack(tmp, {"duration": 400.0}, clock="lockstep", scenario=FIELD,
               extra_plant=["--mission", str(mission)],
               extra_ap=["--mavlink", f"udpin:127.0.0.1:{port}", "--origin",
                         f"{ORIGIN.lat},{ORIGIN.lon},0"])
    g = None
    try:
        assert st.wait_log("autopilot", "MAVLink on udp", 90.0), st.log("autopilot")
        g = Gcs(port)
        g.wait_heartbeat(lambda m: True, timeout=60.0, what="from the vehicle")
        # the streams run on the wall clock, and lockstep runs the dive in a few seconds of it:
        # the receiver's report, the depth, the sensor health and the battery at 10 Hz, so that
        # several of each fall in the dive however fast the machine steps (at 1 Hz one did, in
        # CI; at 24x real time the 20 s between the drains held no BATTERY_STATUS at its 1 Hz)
        for mid in (mav.MAVLINK_MSG_ID_GPS_RAW_INT, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                    mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_BATTERY_STATUS):
            assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 100_000) == mav.MAV_RESULT_ACCEPTED
        assert g.upload([item(150.0, 0.0, 6.0)]) == mav.MAV_MISSION_ACCEPTED
        arm_when_ready(g, timeout=60.0)
        assert g.command(SET_MODE, CUSTOM, 3) == mav.MAV_RESULT_ACCEPTED          # AUTO
        seen = watch(g, until=lambda s: s["surface_fix_t"] is not None, timeout=120.0)
        yield seen
    finally:
        if g is not None:
            g.close()
        st.close()


def watch(g: Gcs, until, timeout: float) -> dict:
    """Record what the station sees, on the vehicle's clock (``time_boot_ms``)."""
    s = {"texts": [], "modes": [], "gps": [], "battery": [], "depth": [], "surface_fix_t": None,
         "gps_enabled": [], "t": 0.0}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not until(s):
        m = g.c.recv_match(blocking=True, timeout=0.1)
        if g.heartbeats and time.monotonic() - g._hb > 0.5:
            g.heartbeat()
        if m is None or m.get_srcSystem() != 1:
            continue
        k = m.get_type()
        if hasattr(m, "time_boot_ms"):
            s["t"] = m.time_boot_ms / 1000.0
        if k == "STATUSTEXT":
            s["texts"].append((s["t"], m.text))
        elif k == "HEARTBEAT":
            if not s["modes"] or s["modes"][-1][1] != m.custom_mode:
                s["modes"].append((s["t"], m.custom_mode))
        elif k == "GLOBAL_POSITION_INT":
            s["depth"].append((s["t"], -m.relative_alt / 1000.0))
        elif k == "GPS_RAW_INT":
            s["gps"].append((m.time_usec / 1e6, m.fix_type, s["depth"][-1][1] if s["depth"] else 0.0))
            if m.fix_type >= mav.GPS_FIX_TYPE_3D_FIX and s["modes"] and s["modes"][-1][1] == 9:
                s["surface_fix_t"] = s["t"]
        elif k == "SYS_STATUS":
            s["gps_enabled"].append((s["t"], bool(m.onboard_control_sensors_enabled
                                                  & mav.MAV_SYS_STATUS_SENSOR_GPS),
                                     s["depth"][-1][1] if s["depth"] else 0.0))
        elif k == "BATTERY_STATUS":
            s["battery"].append((s["t"], m.battery_remaining, m.charge_state, m.voltages[0]))
    return s


def first(texts, fragment):
    return next((t for t, x in texts if fragment in x), None)


def test_low_warns_and_the_mission_goes_on_then_critical_surfaces(run):
    texts = run["texts"]
    t_low = first(texts, "Failsafe: battery low: continue")
    t_crit = first(texts, "Failsafe: battery critical: SURFACE")
    assert t_low is not None and t_crit is not None, texts
    # at the monitor's next reading. A STATUSTEXT has no time of its own: it carries the last
    # vehicle time seen before it, which the 10 Hz wall-clock streams leave up to their period
    # times the lockstep factor stale (0.52 s seen in CI at 10x real time, 1.72 s at 24x): the
    # lower bounds allow 3 s
    assert T_LOW - 3.0 <= t_low < T_LOW + 2.0
    assert T_CRITICAL - 3.0 <= t_crit < T_CRITICAL + 2.0
    modes = run["modes"]
    in_auto = [t for t, m in modes if m == 3]
    assert in_auto and in_auto[0] < t_low                  # AUTO before the low level ...
    assert not any(m != 3 for t, m in modes if in_auto[0] <= t < t_crit)   # ... and after it
    assert any(m == 9 and t >= t_crit for t, m in modes)   # SURFACE at the critical level
    states = {c for t, r, c, v in run["battery"] if t_low + 1.0 < t < t_crit}
    assert states == {mav.MAV_BATTERY_CHARGE_STATE_LOW}
    last = run["battery"][-1]
    assert last[2] == mav.MAV_BATTERY_CHARGE_STATE_CRITICAL and last[1] <= 15


def test_the_receiver_has_no_fix_under_water_and_one_at_the_surface(run):
    gps = run["gps"]
    dived = [f for t, f, d in gps if d > 1.0]
    # the streams run on the wall clock (10 Hz here, see the fixture): a few reports in the
    # dive suffice to show there is no fix
    assert len(dived) >= 3 and set(dived) <= {mav.GPS_FIX_TYPE_NO_FIX}
    # under water the receiver is not in use (not an error for QGC's health view)
    assert not any(on for t, on, d in run["gps_enabled"] if d > 1.0)
    assert run["gps_enabled"][-1][1]
    assert run["surface_fix_t"] is not None                # it came up and got a fix
    depth_at_fix = np.interp(run["surface_fix_t"], *zip(*run["depth"]))
    assert depth_at_fix < 0.5
