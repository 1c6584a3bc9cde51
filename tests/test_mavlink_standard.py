"""What a ground station that does not know ArduSub needs from the vehicle (QGroundControl with
MAV_AUTOPILOT_GENERIC): standard modes, PROTOCOL_VERSION, HOME_POSITION, GPS_RAW_INT, the
battery and its failsafe, AUTOPILOT_VERSION. Real UDP on loopback, the vehicle's ``poll()`` in
a thread with a fake autopilot state (``tests/test_mavlink_vehicle.py``'s harness); the station
parses with the vehicle's own generated dialect, the only one that has the standard-modes
messages and PROTOCOL_VERSION.
"""
from __future__ import annotations

import dataclasses
import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pymap3d
import pytest

from autopilot.process.mavlink import dialect
from autopilot.process.mavlink.vehicle import CAPABILITIES, MODE_ORDER, STANDARD_MODES
from tests.test_mavlink_vehicle import ORIGIN, Gcs, make, settled  # noqa: F401 (fixture)
from auv.vehicle.messages import GnssFix, PowerSample

D = dialect.load()
NAN = math.nan
ARM = D.MAV_CMD_COMPONENT_ARM_DISARM


class Station(Gcs):
    """A ground station on the vehicle's dialect (standard modes, PROTOCOL_VERSION)."""

    def __init__(self, port: int, sysid: int = 250, key: bytes | None = None) -> None:
        super().__init__(port, sysid=sysid)
        self.c.mav = D.MAVLink(self.c, srcSystem=sysid, srcComponent=190)
        self.c.mav.robust_parsing = True
        self.mav = self.c.mav
        if key is not None:
            self.c.setup_signing(key, sign_outgoing=True)
        self.heartbeat()


@pytest.fixture
def station(make):
    """station(**config) -> (vehicle, fake, station); closed at teardown."""
    made = []

    def _station(**cfg):
        v, fake, g, r = make(**cfg)
        s = Station(v.port, key=cfg.get("signing_key"))
        made.append(s)
        s.wait_heartbeat(lambda m: True, what="on the dialect station")
        return v, fake, s

    yield _station
    for s in made:
        s.close()


def power(consumed_ah: float, voltage: float = 25.5, current: float = 4.0, t: float = 0.0,
          capacity: float = 20.0) -> PowerSample:
    return PowerSample(t, t + 0.05, voltage, current, consumed_ah, 1.0 - consumed_ah / capacity)


# ---- standard modes --------------------------------------------------------------------------
def test_available_modes_list_every_mode_with_its_standard_mode(station):
    v, fake, s = station()
    assert s.command(D.MAV_CMD_REQUEST_MESSAGE, D.MAVLINK_MSG_ID_AVAILABLE_MODES, 0) == \
        D.MAV_RESULT_ACCEPTED
    got = {}
    while len(got) < len(MODE_ORDER):
        m = s.wait_msg("AVAILABLE_MODES", timeout=2.0)
        got[m.mode_index] = m
    assert sorted(got) == list(range(1, 8))                   # 1-based, all of them
    names = {m.mode_name: m for m in got.values()}
    assert set(names) == {"STABILIZE", "ALT_HOLD", "AUTO", "GUIDED", "SURFACE", "POSHOLD", "MANUAL"}
    assert all(m.number_modes == 7 for m in got.values())
    assert names["AUTO"].standard_mode == D.MAV_STANDARD_MODE_MISSION
    assert names["POSHOLD"].standard_mode == D.MAV_STANDARD_MODE_POSITION_HOLD
    assert names["SURFACE"].standard_mode == D.MAV_STANDARD_MODE_SAFE_RECOVERY
    assert names["ALT_HOLD"].standard_mode == D.MAV_STANDARD_MODE_ALTITUDE_HOLD
    assert names["GUIDED"].standard_mode == D.MAV_STANDARD_MODE_NON_STANDARD
    assert {n: m.custom_mode for n, m in names.items()} == {
        "STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "SURFACE": 9, "POSHOLD": 16,
        "MANUAL": 19}                                          # ArduSub's numbers
    # one mode by index; an index out of range
    assert s.command(D.MAV_CMD_REQUEST_MESSAGE, D.MAVLINK_MSG_ID_AVAILABLE_MODES, 3) == \
        D.MAV_RESULT_ACCEPTED
    assert s.wait_msg("AVAILABLE_MODES").mode_index == 3
    assert s.command(D.MAV_CMD_REQUEST_MESSAGE, D.MAVLINK_MSG_ID_AVAILABLE_MODES, 8) == \
        D.MAV_RESULT_DENIED
    # the monitor, so a station knows when to reload the list
    assert s.wait_msg("AVAILABLE_MODES_MONITOR", timeout=6.0).seq == 0


def test_current_mode_only_where_the_protocol_is_used(station):
    v, fake, s = station()                  # a station on the plain common dialect ...
    assert s.no_msg("CURRENT_MODE", duration=1.5)            # ... would count them as lost
    assert s.command(D.MAV_CMD_REQUEST_MESSAGE, D.MAVLINK_MSG_ID_AVAILABLE_MODES, 1) == \
        D.MAV_RESULT_ACCEPTED
    s.wait_msg("CURRENT_MODE", timeout=2.0)                  # this link uses it now
    assert v._standard_links == {0}


def test_set_standard_mode_and_current_mode_round_trip(station):
    v, fake, s = station()
    assert s.command(D.MAV_CMD_DO_SET_STANDARD_MODE, D.MAV_STANDARD_MODE_POSITION_HOLD) == \
        D.MAV_RESULT_ACCEPTED                                 # the link uses the protocol
    s.command(D.MAV_CMD_DO_SET_MODE, 1, 19)                   # MANUAL
    s.wait_msg("CURRENT_MODE", lambda m: m.custom_mode == 19)
    s.drain()
    t0 = time.monotonic()
    assert s.command(D.MAV_CMD_DO_SET_STANDARD_MODE, D.MAV_STANDARD_MODE_POSITION_HOLD) == \
        D.MAV_RESULT_ACCEPTED
    cm = s.wait_msg("CURRENT_MODE", lambda m: m.custom_mode == 16, timeout=1.0)
    assert time.monotonic() - t0 < 0.9                        # on the change, not the 1 Hz tick
    assert (cm.standard_mode, cm.intended_custom_mode) == (D.MAV_STANDARD_MODE_POSITION_HOLD, 16)
    s.wait_mode("POSHOLD")
    assert s.command(D.MAV_CMD_DO_SET_STANDARD_MODE, D.MAV_STANDARD_MODE_SAFE_RECOVERY) == \
        D.MAV_RESULT_ACCEPTED
    s.wait_mode("SURFACE")
    # MISSION needs a mission; CRUISE and NON_STANDARD are not modes of this vehicle
    assert s.command(D.MAV_CMD_DO_SET_STANDARD_MODE, D.MAV_STANDARD_MODE_MISSION) == \
        D.MAV_RESULT_DENIED
    assert s.command(D.MAV_CMD_DO_SET_STANDARD_MODE, D.MAV_STANDARD_MODE_CRUISE) == \
        D.MAV_RESULT_FAILED
    assert s.command(D.MAV_CMD_DO_SET_STANDARD_MODE, D.MAV_STANDARD_MODE_NON_STANDARD) == \
        D.MAV_RESULT_FAILED
    assert s.command(D.MAV_CMD_DO_SET_STANDARD_MODE, NAN) == D.MAV_RESULT_FAILED
    # the custom numbers still work, and CURRENT_MODE follows them; ~1 Hz when nothing changes
    assert s.command(D.MAV_CMD_DO_SET_MODE, 1, 2) == D.MAV_RESULT_ACCEPTED      # ALT_HOLD
    s.wait_msg("CURRENT_MODE", lambda m: (m.custom_mode, m.standard_mode)
               == (2, D.MAV_STANDARD_MODE_ALTITUDE_HOLD))
    s.drain()
    t0 = time.monotonic()
    n = 0
    while time.monotonic() - t0 < 3.0:
        m = s.c.recv_match(type="CURRENT_MODE", blocking=True, timeout=0.1)
        n += m is not None
    assert 2 <= n <= 4


def test_a_failsafe_changes_the_mode_not_the_intended_mode(station):
    v, fake, s = station()
    s.set_param("FS_BCN_TIMEOUT", 1.0)
    s.set_param("FS_BCN_ACT", 2)                              # SURFACE
    assert s.command(D.MAV_CMD_DO_SET_STANDARD_MODE, D.MAV_STANDARD_MODE_POSITION_HOLD) == \
        D.MAV_RESULT_ACCEPTED
    assert s.command(ARM, 1) == D.MAV_RESULT_ACCEPTED
    fake.state.last_beacon_fix = time.monotonic() - fake.t0
    fake.beacon_fixes = False
    cm = s.wait_msg("CURRENT_MODE", lambda m: m.custom_mode == 9, timeout=4.0)
    assert cm.intended_custom_mode == 16                      # the station asked for POSHOLD
    assert cm.standard_mode == D.MAV_STANDARD_MODE_SAFE_RECOVERY


# ---- protocol version, MAVLink 1 -------------------------------------------------------------
@pytest.mark.parametrize("signed", [False, True], ids=["no key", "signing"])
def test_protocol_version_is_answered(station, signed):
    key = os.urandom(32) if signed else None
    v, fake, s = station(signing_key=key)
    for cmd, args in ((D.MAV_CMD_REQUEST_MESSAGE, (D.MAVLINK_MSG_ID_PROTOCOL_VERSION,)),
                      (D.MAV_CMD_REQUEST_PROTOCOL_VERSION, (1,))):
        assert s.command(cmd, *args) == D.MAV_RESULT_ACCEPTED
        pv = s.wait_msg("PROTOCOL_VERSION")
        assert (pv.version, pv.max_version) == (200, 200)
        assert pv.min_version == (200 if signed else 100)     # MAVLink 1 cannot be signed
        assert bytes(pv.spec_version_hash) == dialect.spec_hash() != bytes(8)
        assert bytes(pv.library_version_hash) == dialect.library_hash()


def _v1_set_mode(port: int, custom: int) -> None:
    import socket
    from pymavlink.dialects.v10 import common as mav1   # MAVLink 1: this test only (not at collection)
    p = mav1.MAVLink(None, srcSystem=251, srcComponent=190)
    buf = mav1.MAVLink_command_long_message(1, 1, D.MAV_CMD_DO_SET_MODE, 0, 1, custom, 0, 0, 0,
                                            0, 0).pack(p)
    assert buf[0] == 0xFE                                     # a MAVLink 1 frame
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sk:
        sk.sendto(buf, ("127.0.0.1", port))


def test_mavlink1_is_parsed_without_a_key_and_refused_with_one(station):
    v, fake, s = station()
    _v1_set_mode(v.port, 9)
    s.wait_mode("SURFACE")
    key = os.urandom(32)
    v2, fake2, s2 = station(signing_key=key)
    assert s2.command(D.MAV_CMD_DO_SET_MODE, 1, 16) == D.MAV_RESULT_ACCEPTED   # signed v2
    s2.wait_mode("POSHOLD")
    _v1_set_mode(v2.port, 9)
    assert s2.no_msg("HEARTBEAT", lambda m: m.custom_mode == 9, duration=1.0)
    assert v2.counters["mavlink1_refused"] == 1


# ---- home ------------------------------------------------------------------------------------
def test_home_position_is_streamed_and_sent_on_every_change(station):
    v, fake, s = station()
    a = s.wait_msg("HOME_POSITION", timeout=6.0)
    t_a = time.monotonic()
    s.wait_msg("HOME_POSITION", timeout=7.0)
    assert 3.5 < time.monotonic() - t_a < 6.5                 # 0.2 Hz unasked
    assert (a.latitude, a.longitude) == (round(ORIGIN.lat * 1e7), round(ORIGIN.lon * 1e7))
    lat, lon = ORIGIN.lat + 0.001, ORIGIN.lon - 0.002
    s.drain()
    t0 = time.monotonic()                                     # COMMAND_INT: 1e-7 deg exact
    s.mav.command_int_send(1, 1, D.MAV_FRAME_GLOBAL_INT, D.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0,
                           0, round(lat * 1e7), round(lon * 1e7), 0.0)
    assert s.wait_msg("COMMAND_ACK", lambda m: m.command == D.MAV_CMD_DO_SET_HOME).result == \
        D.MAV_RESULT_ACCEPTED
    hp = s.wait_msg("HOME_POSITION", lambda m: m.latitude == round(lat * 1e7), timeout=1.0)
    assert time.monotonic() - t0 < 1.0
    n, e, _ = pymap3d.geodetic2ned(lat, lon, 0.0, ORIGIN.lat, ORIGIN.lon, ORIGIN.alt)
    assert hp.longitude == round(lon * 1e7)
    assert (hp.x, hp.y) == pytest.approx((n, e), abs=0.01)    # about 111 m north, 168 m west
    assert v.commands.home_version == 1
    # COMMAND_LONG carries float32 degrees (about 0.1 m here)
    assert s.command(D.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat + 0.001, lon, 0.0) == \
        D.MAV_RESULT_ACCEPTED
    hp = s.wait_msg("HOME_POSITION", lambda m: abs(m.latitude - round((lat + 0.001) * 1e7)) < 20)
    assert v.commands.home_version == 2
    # "here": the estimate's horizontal position, at the surface
    assert s.command(D.MAV_CMD_DO_SET_HOME, 1) == D.MAV_RESULT_ACCEPTED
    here, _, _ = pymap3d.ned2geodetic(*fake.state.eta[:2], 0.0, ORIGIN.lat, ORIGIN.lon, ORIGIN.alt)
    hp = s.wait_msg("HOME_POSITION", lambda m: m.latitude == round(here * 1e7), timeout=1.0)
    assert (hp.x, hp.y) == pytest.approx(tuple(fake.state.eta[:2]), abs=0.01)
    assert s.command(D.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, NAN, lon, 0.0) == D.MAV_RESULT_DENIED
    assert s.command(D.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 95.0, lon, 0.0) == D.MAV_RESULT_DENIED


# ---- GNSS ------------------------------------------------------------------------------------
def test_gps_raw_int_and_the_gps_bit_follow_the_receiver(station):
    v, fake, s = station(gnss=True)
    st = s.wait_msg("SYS_STATUS")                            # at 3 m: fitted, not in use
    assert st.onboard_control_sensors_present & D.MAV_SYS_STATUS_SENSOR_GPS
    assert not st.onboard_control_sensors_enabled & D.MAV_SYS_STATUS_SENSOR_GPS
    assert not st.onboard_control_sensors_health & D.MAV_SYS_STATUS_SENSOR_GPS
    fake.state = dataclasses.replace(fake.state, depth=0.1)  # surfaced, no fix yet: an error
    st = s.wait_msg("SYS_STATUS", lambda m: m.onboard_control_sensors_enabled
                    & D.MAV_SYS_STATUS_SENSOR_GPS)
    assert not st.onboard_control_sensors_health & D.MAV_SYS_STATUS_SENSOR_GPS
    assert s.wait_msg("GPS_RAW_INT").fix_type == D.GPS_FIX_TYPE_NO_FIX   # no fix yet
    fix = GnssFix(1.0, 1.1, np.array([30.0, -20.0, 0.1]), 1.5)
    fake.state = dataclasses.replace(fake.state, gnss=fix, gnss_alive=True)
    g = s.wait_msg("GPS_RAW_INT", lambda m: m.fix_type == D.GPS_FIX_TYPE_3D_FIX)
    lat, lon, _ = pymap3d.ned2geodetic(30.0, -20.0, 0.0, ORIGIN.lat, ORIGIN.lon, ORIGIN.alt)
    assert (g.lat, g.lon) == (round(lat * 1e7), round(lon * 1e7))
    assert g.h_acc == 1500                                    # mm, the fix's sigma
    assert g.eph == 100                                       # HDOP 1.0 at a 1.5 m UERE
    s.wait_msg("SYS_STATUS", lambda m: m.onboard_control_sensors_health & D.MAV_SYS_STATUS_SENSOR_GPS)
    fake.state = dataclasses.replace(fake.state, gnss_alive=False, depth=3.0)   # dived
    s.wait_msg("GPS_RAW_INT", lambda m: m.fix_type == D.GPS_FIX_TYPE_NO_FIX)
    st = s.wait_msg("SYS_STATUS", lambda m: not m.onboard_control_sensors_enabled
                    & D.MAV_SYS_STATUS_SENSOR_GPS)
    assert not st.onboard_control_sensors_health & D.MAV_SYS_STATUS_SENSOR_GPS


def test_without_a_receiver_there_is_no_gps(station):
    v, fake, s = station()
    st = s.wait_msg("SYS_STATUS")
    assert not st.onboard_control_sensors_present & D.MAV_SYS_STATUS_SENSOR_GPS
    assert s.no_msg("GPS_RAW_INT", duration=1.5)
    assert s.command(D.MAV_CMD_REQUEST_MESSAGE, D.MAVLINK_MSG_ID_GPS_RAW_INT) == D.MAV_RESULT_DENIED


# ---- battery ---------------------------------------------------------------------------------
def test_battery_status_and_sys_status_fields(station):
    v, fake, s = station(battery_capacity_ah=20.0)
    st = s.wait_msg("SYS_STATUS")
    assert st.onboard_control_sensors_present & D.MAV_SYS_STATUS_SENSOR_BATTERY
    assert (st.voltage_battery, st.battery_remaining) == (65535, -1)     # no reading yet
    assert s.no_msg("BATTERY_STATUS", duration=1.2)
    fake.state = dataclasses.replace(fake.state, power=power(2.0, 25.5, 4.0, t=10.0))
    b = s.wait_msg("BATTERY_STATUS")
    assert b.voltages[0] == 25500 and set(b.voltages[1:]) == {65535}      # total in cell 0
    assert (b.current_battery, b.current_consumed, b.battery_remaining) == (400, 2000, 90)
    assert b.time_remaining == pytest.approx(3600 * 18 / 4.0, abs=1)
    assert b.charge_state == D.MAV_BATTERY_CHARGE_STATE_OK
    st = s.wait_msg("SYS_STATUS", lambda m: m.voltage_battery == 25500)
    assert (st.current_battery, st.battery_remaining) == (400, 90)
    assert st.onboard_control_sensors_health & D.MAV_SYS_STATUS_SENSOR_BATTERY
    fake.state = dataclasses.replace(fake.state, power=power(2.01, 25.0, 4.0, t=20.0))
    b = s.wait_msg("BATTERY_STATUS", lambda m: m.current_consumed == 2010)
    assert b.energy_consumed == round(25.5 * 4.0 * 10.0 / 100)           # hJ: V I dt held
    assert v.params["BATT_CAPACITY"] == 20000


def test_battery_failsafe_warns_low_and_surfaces_at_critical(station):
    v, fake, s = station(battery_capacity_ah=20.0)
    fake.state = dataclasses.replace(fake.state, power=power(1.0, t=1.0))
    settled(fake)
    assert s.command(D.MAV_CMD_DO_SET_STANDARD_MODE, D.MAV_STANDARD_MODE_POSITION_HOLD) == \
        D.MAV_RESULT_ACCEPTED
    assert s.command(ARM, 1) == D.MAV_RESULT_ACCEPTED
    fake.state = dataclasses.replace(fake.state, power=power(14.6, t=2.0))       # 5.4 Ah left
    s.wait_text("battery low: continue")
    b = s.wait_msg("BATTERY_STATUS", lambda m: m.charge_state == D.MAV_BATTERY_CHARGE_STATE_LOW)
    assert b.battery_remaining == 27
    s.wait_heartbeat(lambda m: m.custom_mode == 16 and m.system_status == D.MAV_STATE_CRITICAL)
    fake.state = dataclasses.replace(fake.state, power=power(17.2, t=3.0))       # 2.8 Ah left
    s.wait_text("battery critical: SURFACE")
    s.wait_mode("SURFACE")
    s.wait_msg("BATTERY_STATUS", lambda m: m.charge_state == D.MAV_BATTERY_CHARGE_STATE_CRITICAL)
    cm = s.wait_msg("CURRENT_MODE")
    assert (cm.custom_mode, cm.intended_custom_mode) == (9, 16)
    # a battery does not come back: the failsafe stays (a reading that says otherwise is noise)
    fake.state = dataclasses.replace(fake.state, power=power(1.0, t=4.0))
    assert s.no_msg("STATUSTEXT", lambda m: "cleared: battery" in m.text, duration=1.0)
    assert set(v.commands.failsafes) >= {"battery_low", "battery_critical"}
    # disarmed, a critical battery is a pre-arm failure
    assert s.command(ARM, 0) == D.MAV_RESULT_ACCEPTED
    fake.state = dataclasses.replace(fake.state, power=power(17.2, t=5.0))
    settled(fake)
    assert s.command(ARM, 1) == D.MAV_RESULT_DENIED
    s.wait_text("battery critical")


def test_battery_voltage_level_counts_after_its_timer(station):
    v, fake, s = station(battery_capacity_ah=20.0)
    s.set_param("FS_BATT_LOW_VOLT", 24.0)
    s.set_param("FS_BATT_TIMER", 2.0)
    s.set_param("FS_BATT_LOW_ACT", 1)                         # POSHOLD
    fake.state = dataclasses.replace(fake.state, power=power(1.0, 26.0, t=0.0))
    settled(fake)
    assert s.command(D.MAV_CMD_DO_SET_MODE, 1, 0) == D.MAV_RESULT_ACCEPTED       # STABILIZE
    assert s.command(ARM, 1) == D.MAV_RESULT_ACCEPTED
    fake.state = dataclasses.replace(fake.state, power=power(1.0, 23.5, t=10.0))  # a dip
    time.sleep(0.3)
    fake.state = dataclasses.replace(fake.state, power=power(1.0, 23.6, t=11.5))  # 1.5 s < 2
    time.sleep(0.3)
    fake.state = dataclasses.replace(fake.state, power=power(1.0, 24.5, t=12.0))  # recovered
    assert s.no_msg("STATUSTEXT", lambda m: "battery low" in m.text, duration=0.6)
    fake.state = dataclasses.replace(fake.state, power=power(1.0, 23.5, t=20.0))
    time.sleep(0.3)
    fake.state = dataclasses.replace(fake.state, power=power(1.0, 23.4, t=22.0))  # 2 s below
    s.wait_text("battery low: POSHOLD")
    s.wait_mode("POSHOLD")


# ---- identity --------------------------------------------------------------------------------
def test_autopilot_version_is_1_0_0_official_with_the_real_capabilities(station):
    v, fake, s = station()
    assert s.command(D.MAV_CMD_REQUEST_MESSAGE, D.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == \
        D.MAV_RESULT_ACCEPTED
    av = s.wait_msg("AUTOPILOT_VERSION")
    sw = av.flight_sw_version
    assert (sw >> 24, (sw >> 16) & 0xFF, (sw >> 8) & 0xFF, sw & 0xFF) == (1, 0, 0, 255)
    assert av.capabilities == CAPABILITIES
    has = {name for name in dir(D) if name.startswith("MAV_PROTOCOL_CAPABILITY_")
           and not name.endswith("ENUM_END") and av.capabilities & getattr(D, name)}
    assert has == {f"MAV_PROTOCOL_CAPABILITY_{n}" for n in (
        "MISSION_INT", "MISSION_FLOAT", "MAVLINK2", "PARAM_FLOAT", "COMMAND_INT",
        "SET_POSITION_TARGET_LOCAL_NED")}
    assert set(STANDARD_MODES) == set(MODE_ORDER)
