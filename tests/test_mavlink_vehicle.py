"""The MAVLink vehicle side over real UDP on loopback, tested the way a ground station sees it
(in the style of ArduPilot's autotest: one test per behaviour, ``wait_*`` helpers that name what
was not reached). The vehicle's ``poll()`` runs in a background thread at 50 Hz with a fake
autopilot state; the client is a pymavlink connection (``udpout:127.0.0.1:PORT``).

Expected values are computed here independently: pressure from ρ g d, PWM from the thrust
fraction, latitude from the local meridian radius, mode numbers from pymavlink's ArduSub table.
"""
from __future__ import annotations

import dataclasses
import math
import os
import random
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from autopilot.process.mavlink import (MODES, MavlinkConfig, MavlinkVehicle, MissionLimits, ParamSpec,
                               ParamTable, VehicleState, load_signing_key, write_signing_key)
from auv.vehicle.mission import Origin

ORIGIN = Origin(41.1854, -8.7060, 0.0)
SUB_MODES = mavutil.mode_mapping_bynumber(mav.MAV_TYPE_SUBMARINE)   # number -> ArduSub name
NAN = math.nan


def good_state() -> VehicleState:
    return VehicleState(
        t=0.0, eta=np.array([10.0, -5.0, 3.0, 0.05, -0.1, 0.5]),
        nu=np.array([1.0, 0.1, 0.0, 0.01, 0.02, 0.03]), ref_pos=np.array([12.0, -5.0, 4.0]),
        att_d=np.array([0.0, -0.05, 0.6]), thrust=np.array([25.0, -25.0, 0.0, 50.0]),
        thrust_min=np.full(4, -50.0), thrust_max=np.full(4, 50.0), observer_converged=True,
        ins_alive=True, depth_alive=True, beacon_alive=True, last_beacon_fix=0.0,
        loop_hz=50.0, late_p99_ms=0.2, overruns=1, H_s=12.5, theta_hat=[0.1, -0.2],
        depth=3.0, mission_seq=0, reached_seq=-1)


class FakeAutopilot:
    """The state the test controls; t follows the wall clock, the beacon fix tracks t unless
    ``beacon_fixes`` is False."""

    def __init__(self) -> None:
        self.state = good_state()
        self.beacon_fixes = True
        self.t0 = time.monotonic()

    def snapshot(self, now: float) -> VehicleState:
        t = now - self.t0
        fix = t if self.beacon_fixes else self.state.last_beacon_fix
        return dataclasses.replace(self.state, t=t, last_beacon_fix=fix)


class Runner:
    """poll() at 50 Hz in a thread; any exception out of poll() is kept and fails the test."""

    def __init__(self, vehicle: MavlinkVehicle, fake: FakeAutopilot, rate: float = 50.0):
        self.v, self.fake, self.period = vehicle, fake, 1.0 / rate
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self.polls = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        nxt = time.monotonic()
        try:
            while not self.stop.is_set():
                now = time.monotonic()
                self.v.poll(now, self.fake.snapshot(now))
                self.polls += 1
                nxt += self.period
                self.stop.wait(max(0.0, nxt - time.monotonic()))
        except BaseException as exc:          # noqa: BLE001 - reported by the test
            self.error = exc


def settled(fake, polls: int = 2, timeout: float = 5.0) -> None:
    """Wait until the vehicle has polled ``polls`` more times, so a state just set on ``fake``
    is the one its next command is judged on (under load a command sent right after the
    assignment can otherwise meet the previous snapshot)."""
    r = fake.runner
    target, deadline = r.polls + polls, time.monotonic() + timeout
    while r.polls < target and time.monotonic() < deadline:
        time.sleep(0.005)


class Gcs:
    """A pymavlink ground station with autotest-style waits. Sends its HEARTBEAT every 0.5 s
    while waiting (unless ``heartbeats`` is False)."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190,
                 key: bytes | None = None) -> None:
        self.c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid,
                                            source_component=compid, dialect="common")
        if key is not None:
            self.c.setup_signing(key, sign_outgoing=True)
        self.mav = self.c.mav
        self.heartbeats = True
        self._hb = 0.0
        self.heartbeat()

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self._hb = time.monotonic()

    def drain(self) -> None:
        while self.c.recv_msg() is not None:
            pass

    def wait_msg(self, kind, cond=lambda m: True, timeout: float = 3.0, what: str = ""):
        deadline = time.monotonic() + timeout
        kinds = [kind] if isinstance(kind, str) else list(kind)
        while True:
            now = time.monotonic()
            if self.heartbeats and now - self._hb > 0.5:
                self.heartbeat()
            if now > deadline:
                raise AssertionError(f"no {kind} {what} within {timeout:g} s")
            m = self.c.recv_match(type=kinds, blocking=True, timeout=0.05)
            if m is not None and cond(m):
                return m

    def no_msg(self, kind, cond=lambda m: True, duration: float = 1.0) -> bool:
        try:
            self.wait_msg(kind, cond, duration)
        except AssertionError:
            return True
        return False

    def command(self, cmd: int, *params: float, timeout: float = 3.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.drain()
        self.mav.command_long_send(1, 1, cmd, 0, *p)
        return self.wait_msg("COMMAND_ACK", lambda m: m.command == cmd, timeout,
                             f"for command {cmd}").result

    def wait_heartbeat(self, cond, timeout: float = 3.0, what: str = ""):
        return self.wait_msg("HEARTBEAT", lambda m: m.get_srcSystem() == 1 and cond(m),
                             timeout, what)

    def wait_mode(self, name: str, timeout: float = 3.0):
        return self.wait_heartbeat(lambda m: SUB_MODES.get(m.custom_mode) == name, timeout,
                                   f"in mode {name}")

    def wait_text(self, fragment: str, timeout: float = 3.0):
        return self.wait_msg("STATUSTEXT", lambda m: fragment in m.text, timeout,
                             f"saying {fragment!r}")

    # mission protocol, client side
    def upload(self, items: list[tuple], timeout: float = 3.0, mission_type: int = 0) -> int:
        """items: MISSION_ITEM_INT argument tuples without target/seq/mission_type. Returns
        the MISSION_ACK type."""
        self.drain()
        self.mav.mission_count_send(1, 1, len(items), mission_type)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.wait_msg(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                              timeout=max(0.05, deadline - time.monotonic()))
            if m.get_type() == "MISSION_ACK":
                return m.type
            assert (m.target_system, m.target_component) == (self.mav.srcSystem, self.mav.srcComponent)
            self.send_item(m.seq, items[m.seq] if m.seq < len(items) else items[-1])
        raise AssertionError("upload did not finish")

    def send_item(self, seq: int, it: tuple) -> None:
        frame, cmd, p1, p2, p3, p4, x, y, z = it
        self.mav.mission_item_int_send(1, 1, seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z, 0)

    def download(self, request_kind: str = "MISSION_REQUEST_INT") -> list:
        self.drain()
        self.mav.mission_request_list_send(1, 1, 0)
        n = self.wait_msg("MISSION_COUNT").count
        out = []
        for seq in range(n):
            if request_kind == "MISSION_REQUEST_INT":
                self.mav.mission_request_int_send(1, 1, seq, 0)
            else:
                self.mav.mission_request_send(1, 1, seq, 0)
            out.append(self.wait_msg("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s))
        self.mav.mission_ack_send(1, 1, mav.MAV_MISSION_ACCEPTED, 0)
        return out

    def set_param(self, name: str, value: float):
        self.drain()
        self.mav.param_set_send(1, 1, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32)
        return self.wait_msg("PARAM_VALUE", lambda m: m.param_id == name, what=name)

    def close(self) -> None:
        self.c.close()


@pytest.fixture
def make():
    """make(**config) -> (vehicle, fake, gcs, runner); everything is closed at teardown."""
    made: list = []

    def _make(params: ParamTable | None = None, gcs_key: bytes | None = None,
              fast_heartbeat: bool = True, **cfg):
        if fast_heartbeat:                # 10 Hz: mode waits take 0.1 s, not 1 s
            cfg["stream_rates"] = {"HEARTBEAT": 10.0, **cfg.get("stream_rates", {})}
        v = MavlinkVehicle(MavlinkConfig(ORIGIN, url="udpin:127.0.0.1:0", **cfg), params)
        fake = FakeAutopilot()
        r = Runner(v, fake)
        fake.runner = r                   # settled(fake): wait for the vehicle to see a new state
        made.append((v, r, []))
        r.thread.start()
        g = Gcs(v.port, key=gcs_key)
        made[-1][2].append(g)
        g.wait_heartbeat(lambda m: True, what="from the vehicle")
        return v, fake, g, r

    yield _make
    for v, r, clients in made:
        r.stop.set()
        r.thread.join(timeout=2.0)
        for g in clients:
            g.close()
        v.close()
        assert r.error is None, f"poll() raised {r.error!r}"


WP = mav.MAV_CMD_NAV_WAYPOINT
REL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def wp(dn: float, de: float, alt: float, hold: float = 0.0) -> tuple:
    lat = int(round((ORIGIN.lat + dn / 111_000) * 1e7))
    lon = int(round((ORIGIN.lon + de / 84_000) * 1e7))
    return (REL, WP, hold, 1.0, 0.0, NAN, lat, lon, alt)


MISSION_A = [wp(0, 0, -2), wp(20, 0, -5, 3.0), (2, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 1.2, -1, 0,
                                                 0, 0, 0),
             (REL, mav.MAV_CMD_NAV_LOITER_TIME, 10.0, 0, 0, NAN, *wp(20, 20, -5)[6:]),
             (REL, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0)]


# ---- 1. identity ----------------------------------------------------------------------------
def test_heartbeat_identity(make):
    v, fake, g, _ = make(fast_heartbeat=False)
    hb = g.wait_heartbeat(lambda m: True)
    assert hb.type == mav.MAV_TYPE_SUBMARINE
    assert hb.autopilot == mav.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mav.MAV_STATE_STANDBY
    assert SUB_MODES[hb.custom_mode] == "MANUAL"
    assert hb.get_msgbuf()[0] == 0xFD                       # MAVLink 2 on the wire
    t0 = time.monotonic()
    g.wait_heartbeat(lambda m: True)
    g.wait_heartbeat(lambda m: True)
    assert 1.2 < time.monotonic() - t0 < 3.0                # two more at 1 Hz


def test_mode_table_matches_ardusub():
    for name, num in MODES.items():
        assert SUB_MODES[num] == name


# ---- 2. commands ----------------------------------------------------------------------------
def test_modes_by_number_and_by_name(make):
    v, fake, g, _ = make()
    by_name = {n: k for k, n in SUB_MODES.items()}
    for name in ("STABILIZE", "ALT_HOLD", "POSHOLD", "GUIDED", "SURFACE", "MANUAL"):
        assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, by_name[name], NAN) == \
            mav.MAV_RESULT_ACCEPTED, name
        hb = g.wait_mode(name)
        assert bool(hb.base_mode & mav.MAV_MODE_FLAG_GUIDED_ENABLED) == (name == "GUIDED")
        assert v.commands.mode_name == name
    for name in ("ACRO", "CIRCLE"):                          # ArduSub modes not flown here
        assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, by_name[name]) == mav.MAV_RESULT_DENIED
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, 3) == mav.MAV_RESULT_DENIED   # no mission
    g.wait_text("AUTO needs a mission")
    assert g.upload(MISSION_A) == mav.MAV_MISSION_ACCEPTED
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, 3) == mav.MAV_RESULT_ACCEPTED  # MAVProxy
    hb = g.wait_mode("AUTO")
    assert hb.base_mode & mav.MAV_MODE_FLAG_AUTO_ENABLED
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, 4, 0) == mav.MAV_RESULT_ACCEPTED
    g.wait_mode("GUIDED")
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 129, 4, 4) == mav.MAV_RESULT_ACCEPTED  # MAVSDK
    g.wait_mode("AUTO")
    g.drain()
    g.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2)          # SET_MODE msg
    ack = g.wait_msg("COMMAND_ACK", lambda m: m.command == mav.MAVLINK_MSG_ID_SET_MODE)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    g.wait_mode("ALT_HOLD")
    assert not v.commands.armed                               # base_mode 129 never arms


def test_arming_and_prearm_refusal(make):
    v, fake, g, _ = make()
    fake.state.observer_converged = False
    fake.state.beacon_alive = False
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, NAN, NAN, NAN, NAN, NAN) == \
        mav.MAV_RESULT_DENIED
    txt = g.wait_text("PreArm")
    assert "observer not converged" in txt.text and "beacon" in txt.text
    assert not v.commands.armed
    fake.state.observer_converged = True
    fake.state.beacon_alive = True
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, NAN, NAN, NAN, NAN, NAN) == \
        mav.MAV_RESULT_ACCEPTED
    hb = g.wait_heartbeat(lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.system_status == mav.MAV_STATE_ACTIVE and v.commands.armed
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_ACCEPTED
    g.wait_heartbeat(lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
                     and m.system_status == mav.MAV_STATE_STANDBY)
    fake.state.depth_alive = False                            # force-arm skips the checks
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_DENIED
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196) == mav.MAV_RESULT_ACCEPTED
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, NAN) == mav.MAV_RESULT_DENIED


def test_commands_always_answered(make):
    v, fake, g, _ = make()
    assert g.command(31999) == mav.MAV_RESULT_UNSUPPORTED          # unknown
    assert g.command(mav.MAV_CMD_DO_SET_SERVO, 1, 1500) == mav.MAV_RESULT_UNSUPPORTED
    g.drain()
    g.mav.command_int_send(1, 1, 0, mav.MAV_CMD_DO_SET_MODE, 0, 0, 1, 9, NAN, NAN, 0, 0, NAN)
    ack = g.wait_msg("COMMAND_ACK", lambda m: m.command == mav.MAV_CMD_DO_SET_MODE)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    g.wait_mode("SURFACE")
    assert g.command(mav.MAV_CMD_MISSION_START) == mav.MAV_RESULT_DENIED   # no mission
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, 0) == mav.MAV_RESULT_ACCEPTED
    assert g.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mav.MAV_RESULT_ACCEPTED
    g.wait_mode("SURFACE")
    # REQUEST_MESSAGE: AUTOPILOT_VERSION, HOME_POSITION, a telemetry message, an unknown id
    assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == \
        mav.MAV_RESULT_ACCEPTED
    av = g.wait_msg("AUTOPILOT_VERSION")
    need = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)
    assert av.capabilities & need == need
    assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION) == \
        mav.MAV_RESULT_ACCEPTED
    hp = g.wait_msg("HOME_POSITION")
    assert (hp.latitude, hp.longitude) == (round(ORIGIN.lat * 1e7), round(ORIGIN.lon * 1e7))
    assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_SCALED_PRESSURE) == \
        mav.MAV_RESULT_ACCEPTED
    g.wait_msg("SCALED_PRESSURE")
    assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, 9999) == mav.MAV_RESULT_DENIED
    assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, NAN) == mav.MAV_RESULT_DENIED
    # a command for another system is not ours: no answer
    g.drain()
    g.mav.command_long_send(7, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert g.no_msg("COMMAND_ACK", duration=0.5)
    # TIMESYNC is answered with our time and the request's ts1
    g.mav.timesync_send(0, 123456789)
    ts = g.wait_msg("TIMESYNC", lambda m: m.ts1 == 123456789)
    assert ts.tc1 > 0


def test_guided_target(make):
    v, fake, g, _ = make()
    mask = 0b100111111000                                       # position + yaw
    g.mav.set_position_target_local_ned_send(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, mask, 5.0, 6.0,
                                             7.0, 0, 0, 0, 0, 0, 0, 1.0, 0)
    time.sleep(0.2)
    assert v.commands.guided_target is None                    # not in GUIDED: ignored
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_ACCEPTED
    g.mav.set_position_target_local_ned_send(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, mask, 5.0, 6.0,
                                             7.0, 0, 0, 0, 0, 0, 0, 1.0, 0)
    deadline = time.monotonic() + 2
    while v.commands.guided_target is None and time.monotonic() < deadline:
        time.sleep(0.02)
    tg = v.commands.guided_target
    assert tg is not None and (tg.x, tg.y, tg.z) == (5.0, 6.0, 7.0)
    assert tg.yaw == pytest.approx(1.0)


# ---- 3. telemetry ---------------------------------------------------------------------------
DEFAULT_HZ = {"HEARTBEAT": 1, "SYS_STATUS": 1, "SYSTEM_TIME": 1, "ATTITUDE": 10,
              "LOCAL_POSITION_NED": 5, "GLOBAL_POSITION_INT": 5, "VFR_HUD": 4,
              "SCALED_PRESSURE": 2, "SERVO_OUTPUT_RAW": 2, "NAV_CONTROLLER_OUTPUT": 2,
              "POSITION_TARGET_LOCAL_NED": 2, "MISSION_CURRENT": 1}


def count_for(g: Gcs, seconds: float) -> tuple[dict[str, int], dict[str, object]]:
    g.drain()
    counts: dict[str, int] = {}
    last: dict[str, object] = {}
    nvf: dict[str, float] = {}
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        m = g.c.recv_match(blocking=True, timeout=0.05)
        if m is None:
            continue
        k = m.get_type()
        counts[k] = counts.get(k, 0) + 1
        last[k] = m
        if k == "NAMED_VALUE_FLOAT":
            nvf[m.name] = m.value
    last["nvf"] = nvf
    return counts, last


def test_streams_default_rates_and_values(make):
    v, fake, g, _ = make(fast_heartbeat=False)
    W = 3.0
    counts, last = count_for(g, W)
    for name, hz in DEFAULT_HZ.items():
        n = counts.get(name, 0)
        assert abs(n - hz * W) <= max(1.5, 0.3 * hz * W), f"{name}: {n} in {W} s, want {hz} Hz"
    s = good_state()
    att = last["ATTITUDE"]
    assert (att.roll, att.pitch, att.yaw) == pytest.approx(tuple(s.eta[3:]), abs=1e-6)
    # GLOBAL_POSITION_INT: flat-earth check of pymap3d (meridian/normal radii of WGS-84)
    gp = last["GLOBAL_POSITION_INT"]
    a, e2 = 6378137.0, 6.69437999014e-3
    phi = math.radians(ORIGIN.lat)
    rm = a * (1 - e2) / (1 - e2 * math.sin(phi) ** 2) ** 1.5
    rn = a / math.sqrt(1 - e2 * math.sin(phi) ** 2)
    assert gp.lat * 1e-7 == pytest.approx(ORIGIN.lat + math.degrees(s.eta[0] / rm), abs=2e-7)
    assert gp.lon * 1e-7 == pytest.approx(
        ORIGIN.lon + math.degrees(s.eta[1] / (rn * math.cos(phi))), abs=2e-7)
    assert gp.relative_alt == -3000 and abs(gp.alt - (-3000)) <= 2
    assert gp.hdg == round(math.degrees(0.5) * 100)
    lp = last["LOCAL_POSITION_NED"]
    assert (lp.x, lp.y, lp.z) == pytest.approx((10.0, -5.0, 3.0))
    sp = last["SCALED_PRESSURE"]
    assert sp.press_abs == pytest.approx(1013.25 + 1025 * 9.80665 * 3.0 / 100, rel=1e-6)
    so = last["SERVO_OUTPUT_RAW"]
    assert (so.servo1_raw, so.servo2_raw, so.servo3_raw, so.servo4_raw, so.servo5_raw) == \
        (1700, 1300, 1500, 1900, 0)
    pt = last["POSITION_TARGET_LOCAL_NED"]
    assert (pt.x, pt.y, pt.z, pt.yaw) == pytest.approx((12.0, -5.0, 4.0, 0.6))
    nav = last["NAV_CONTROLLER_OUTPUT"]
    assert nav.wp_dist == 2 and nav.target_bearing == 0
    hud = last["VFR_HUD"]
    assert hud.alt == pytest.approx(-3.0) and hud.heading == round(math.degrees(0.5))
    st = last["SYS_STATUS"]
    assert st.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    assert last["MISSION_CURRENT"].mission_state == mav.MISSION_STATE_NO_MISSION
    nvf = last["nvf"]
    assert nvf["H_s"] == pytest.approx(12.5) and nvf["loop_hz"] == pytest.approx(50.0)
    assert nvf["late_p99"] == pytest.approx(0.2) and nvf["overruns"] == 1.0
    assert nvf["theta1"] == pytest.approx(-0.2)
    assert abs(last["SYSTEM_TIME"].time_unix_usec * 1e-6 - time.time()) < 5


def test_set_message_interval(make):
    v, fake, g, _ = make()
    att = mav.MAVLINK_MSG_ID_ATTITUDE
    assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, att, 40_000) == mav.MAV_RESULT_ACCEPTED
    counts, _ = count_for(g, 1.5)
    assert 28 <= counts.get("ATTITUDE", 0) <= 47                   # 25 Hz
    assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1) == mav.MAV_RESULT_ACCEPTED
    counts, _ = count_for(g, 0.6)
    assert counts.get("ATTITUDE", 0) == 0
    assert counts.get("GLOBAL_POSITION_INT", 0) >= 2               # others unchanged
    assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0) == mav.MAV_RESULT_ACCEPTED
    counts, _ = count_for(g, 1.5)
    assert 10 <= counts.get("ATTITUDE", 0) <= 20                   # default 10 Hz again
    hp = mav.MAVLINK_MSG_ID_HOME_POSITION                          # 0.2 Hz by default
    assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, hp, 200_000) == mav.MAV_RESULT_ACCEPTED
    counts, _ = count_for(g, 1.0)
    assert 3 <= counts.get("HOME_POSITION", 0) <= 7
    assert g.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, hp) == mav.MAV_RESULT_ACCEPTED
    assert g.wait_msg("MESSAGE_INTERVAL").interval_us == 200_000
    assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == mav.MAV_RESULT_DENIED
    assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, att, NAN) == mav.MAV_RESULT_DENIED


# ---- 4. mission -----------------------------------------------------------------------------
def same_items(got, sent) -> None:
    assert len(got) == len(sent)
    for m, it in zip(got, sent):
        frame, cmd, p1, p2, p3, p4, x, y, z = it
        assert (m.frame, m.command, m.x, m.y) == (frame, cmd, x, y)
        for a, b in ((m.param1, p1), (m.param2, p2), (m.param3, p3), (m.param4, p4),
                     (m.z, z)):
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b)


def test_mission_round_trip(make):
    v, fake, g, _ = make()
    assert g.upload(MISSION_A) == mav.MAV_MISSION_ACCEPTED
    assert len(v.commands.mission) == 5 and v.commands.mission_version == 1
    assert v.commands.mission[1].lat == pytest.approx(MISSION_A[1][6] * 1e-7)
    same_items(g.download(), MISSION_A)
    same_items(g.download("MISSION_REQUEST"), MISSION_A)
    g.mav.mission_request_int_send(1, 1, 9, 0)
    assert g.wait_msg("MISSION_ACK").type == mav.MAV_MISSION_INVALID_SEQUENCE
    g.mav.mission_set_current_send(1, 1, 3)
    assert g.wait_msg("MISSION_CURRENT", lambda m: m.seq == 3).total == 5
    assert v.commands.mission_current == 3
    # MISSION_START -> AUTO, armed: ACTIVE; the autopilot reports item 1 reached
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert g.command(mav.MAV_CMD_MISSION_START, 0, NAN) == mav.MAV_RESULT_ACCEPTED
    g.wait_mode("AUTO")
    g.wait_msg("MISSION_CURRENT", lambda m: m.mission_state == mav.MISSION_STATE_ACTIVE)
    fake.state.reached_seq = 1
    assert g.wait_msg("MISSION_ITEM_REACHED").seq == 1
    assert g.wait_msg("MISSION_ITEM_REACHED").seq == 2              # the DO item after it
    fake.state.reached_seq = 4      # two items reached between polls: each is reported, in order
    assert g.wait_msg("MISSION_ITEM_REACHED").seq == 3
    assert g.wait_msg("MISSION_ITEM_REACHED").seq == 4
    g.wait_msg("MISSION_CURRENT", lambda m: m.mission_state == mav.MISSION_STATE_COMPLETE)
    g.mav.mission_clear_all_send(1, 1, 0)
    assert g.wait_msg("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    assert v.commands.mission == () and v.commands.mission_version == 2
    g.wait_mode("POSHOLD")                                  # cleared while in AUTO
    assert g.download() == []


def test_interrupted_upload_keeps_old_mission(make):
    v, fake, g, _ = make(mission_retry_s=0.2, mission_max_tries=3)
    assert g.upload(MISSION_A) == mav.MAV_MISSION_ACCEPTED
    old = v.commands.mission
    g.drain()
    g.mav.mission_count_send(1, 1, 3, 0)
    g.wait_msg("MISSION_REQUEST_INT", lambda m: m.seq == 0)
    g.send_item(0, wp(1, 1, -1))
    g.wait_msg("MISSION_REQUEST_INT", lambda m: m.seq == 1)
    t0 = time.monotonic()                       # then silence: the vehicle asks again, gives up
    g.wait_msg("MISSION_REQUEST_INT", lambda m: m.seq == 1, timeout=1.0, what="(retry)")
    ack = g.wait_msg("MISSION_ACK", timeout=2.0)
    assert ack.type == mav.MAV_MISSION_OPERATION_CANCELLED
    assert 0.3 < time.monotonic() - t0 < 1.5
    assert v.commands.mission is old and v.commands.mission_version == 1
    g.wait_text("abandoned")
    # an upload cancelled by the GCS, and a MISSION_COUNT from a second GCS while one runs
    g.mav.mission_count_send(1, 1, 2, 0)
    g.wait_msg("MISSION_REQUEST_INT", lambda m: m.seq == 0)
    g2 = Gcs(v.port, sysid=254)
    try:
        g2.mav.mission_count_send(1, 1, 2, 0)
        assert g2.wait_msg("MISSION_ACK").type == mav.MAV_MISSION_DENIED
    finally:
        g2.close()
    g.mav.mission_ack_send(1, 1, mav.MAV_MISSION_OPERATION_CANCELLED, 0)
    g.wait_text("cancelled by the GCS")
    assert v.commands.mission is old


def test_invalid_items_rejected_with_their_code(make):
    v, fake, g, _ = make(limits=MissionLimits(max_items=20))
    assert g.upload(MISSION_A) == mav.MAV_MISSION_ACCEPTED
    old = v.commands.mission
    good = wp(5, 5, -3)
    cases = [
        ((REL, 999, 0, 0, 0, 0, *good[6:]), mav.MAV_MISSION_UNSUPPORTED),
        ((mav.MAV_FRAME_BODY_NED, WP, 0, 0, 0, 0, *good[6:]), mav.MAV_MISSION_UNSUPPORTED_FRAME),
        ((REL, WP, -1.0, 0, 0, 0, *good[6:]), mav.MAV_MISSION_INVALID_PARAM1),
        ((REL, WP, 0, -2.0, 0, 0, *good[6:]), mav.MAV_MISSION_INVALID_PARAM2),
        ((REL, WP, 0, 0, math.inf, 0, *good[6:]), mav.MAV_MISSION_INVALID_PARAM3),
        ((REL, WP, 0, 0, 0, 0, 950_000_000, good[7], -3), mav.MAV_MISSION_INVALID_PARAM5_X),
        ((REL, WP, 0, 0, 0, 0, good[6], 1_900_000_000, -3), mav.MAV_MISSION_INVALID_PARAM6_Y),
        ((REL, WP, 0, 0, 0, 0, good[6], good[7], -500.0), mav.MAV_MISSION_INVALID_PARAM7),
        ((REL, WP, 0, 0, 0, 0, good[6], good[7], 20.0), mav.MAV_MISSION_INVALID_PARAM7),
        ((REL, WP, 0, 0, 0, 0, good[6], good[7], NAN), mav.MAV_MISSION_INVALID_PARAM7),
        ((REL, mav.MAV_CMD_NAV_LOITER_TIME, NAN, 0, 0, 0, *good[6:]),
         mav.MAV_MISSION_INVALID_PARAM1),
        ((2, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 10.0, -1, 0, 0, 0, 0),
         mav.MAV_MISSION_INVALID_PARAM2),
    ]
    for bad, code in cases:
        assert g.upload([good, bad, good]) == code, (bad, code)
        assert v.commands.mission is old
    # an item with a seq past the count
    g.drain()
    g.mav.mission_count_send(1, 1, 2, 0)
    g.wait_msg("MISSION_REQUEST_INT", lambda m: m.seq == 0)
    g.send_item(5, good)
    assert g.wait_msg("MISSION_ACK").type == mav.MAV_MISSION_INVALID_SEQUENCE
    g.drain()
    g.mav.mission_count_send(1, 1, 21, 0)
    assert g.wait_msg("MISSION_ACK").type == mav.MAV_MISSION_NO_SPACE
    assert g.upload([good], mission_type=mav.MAV_MISSION_TYPE_FENCE) == \
        mav.MAV_MISSION_UNSUPPORTED
    assert v.commands.mission is old
    assert g.upload([good] * 3) == mav.MAV_MISSION_ACCEPTED                 # NaN param4 is fine
    assert len(v.commands.mission) == 3


# ---- 5. parameters --------------------------------------------------------------------------
def test_params_set_get_and_range(make):
    seen = []
    table = ParamTable([ParamSpec("K_P", 2.0, 0.0, 10.0), ParamSpec("SPEED", 1.0, 0.1, 2.5)],
                       on_change=lambda n, x: seen.append((n, x)))
    v, fake, g, _ = make(params=table)
    g.drain()
    g.mav.param_request_list_send(1, 1)
    got = {}
    while len(got) < len(table):
        m = g.wait_msg("PARAM_VALUE")
        got[m.param_id] = (m.param_value, m.param_index, m.param_count, m.param_type)
    assert got["K_P"] == (2.0, 0, len(table), mav.MAV_PARAM_TYPE_REAL32)
    assert "FS_GCS_TIMEOUT" in got
    g.mav.param_request_read_send(1, 1, b"SPEED", -1)
    assert g.wait_msg("PARAM_VALUE").param_value == pytest.approx(1.0)
    g.mav.param_request_read_send(1, 1, b"", 0)
    assert g.wait_msg("PARAM_VALUE").param_id == "K_P"
    assert g.set_param("K_P", 4.5).param_value == 4.5
    assert table["K_P"] == 4.5 and seen == [("K_P", 4.5)]
    assert table.take_changes() == {"K_P": 4.5} and table.take_changes() == {}
    assert g.set_param("K_P", 11.0).param_value == 4.5                # out of range
    g.wait_text("refused")
    assert g.set_param("SPEED", NAN).param_value == pytest.approx(1.0)
    assert table.take_changes() == {}
    g.mav.param_set_send(1, 1, b"NOPE", 1.0, mav.MAV_PARAM_TYPE_REAL32)
    g.wait_text("unknown parameter NOPE")


# ---- 6. failsafes ---------------------------------------------------------------------------
def arm(g: Gcs) -> None:
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED


def test_failsafe_gcs_link_loss_surfaces(make):
    v, fake, g, _ = make()
    g.set_param("FS_GCS_TIMEOUT", 1.0)
    g.set_param("FS_GCS_ACT", 2)                   # SURFACE (the default is continue)
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_ACCEPTED
    arm(g)
    g.heartbeats = False
    t0 = time.monotonic()
    g.wait_text("GCS link lost: SURFACE", timeout=3.0)
    assert 0.8 < time.monotonic() - t0 < 2.5
    hb = g.wait_mode("SURFACE")
    assert hb.system_status == mav.MAV_STATE_CRITICAL
    assert v.commands.failsafes == {"gcs": 2}
    g.heartbeats = True
    g.heartbeat()
    g.wait_text("Failsafe cleared: GCS link")
    g.wait_heartbeat(lambda m: m.system_status == mav.MAV_STATE_ACTIVE)


def test_failsafe_sensor_loss(make):
    v, fake, g, _ = make()
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, 16) == mav.MAV_RESULT_ACCEPTED
    arm(g)
    fake.state.depth_alive = False
    g.wait_text("sensor loss: SURFACE")
    g.wait_mode("SURFACE")
    st = g.wait_msg("SYS_STATUS", lambda m: not m.onboard_control_sensors_health
                    & mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
    assert st.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_3D_GYRO


def test_failsafe_beacon_outage_poshold_and_continue(make):
    v, fake, g, _ = make()
    g.set_param("FS_BCN_TIMEOUT", 1.0)
    g.set_param("FS_BCN_ACT", 1)                   # POSHOLD (the default is continue)
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_ACCEPTED
    arm(g)
    fake.state.last_beacon_fix = time.monotonic() - fake.t0
    fake.beacon_fixes = False
    g.wait_text("beacon outage: POSHOLD", timeout=3.0)
    g.wait_mode("POSHOLD")
    st = g.wait_msg("SYS_STATUS")                 # an acoustic fix is not a GPS: no bit
    assert not st.onboard_control_sensors_present & mav.MAV_SYS_STATUS_SENSOR_GPS
    fake.beacon_fixes = True
    g.wait_text("Failsafe cleared: beacon")
    # action "continue": reported, the mode stays
    g.set_param("FS_BCN_ACT", 0)
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_ACCEPTED
    fake.state.last_beacon_fix = time.monotonic() - fake.t0
    fake.beacon_fixes = False
    g.wait_text("beacon outage: continue", timeout=3.0)
    time.sleep(0.3)
    assert v.commands.mode_name == "GUIDED" and v.commands.failsafes == {"beacon": 0}


# ---- 7. signing -----------------------------------------------------------------------------
def test_signing_refuses_unsigned_and_accepts_signed(make, tmp_path):
    key = write_signing_key(tmp_path / "mavlink.key")
    assert load_signing_key(tmp_path / "mavlink.key") == key
    assert (tmp_path / "mavlink.key").stat().st_mode & 0o077 == 0
    v, fake, g, _ = make(signing_key=key)                 # g has no key: telemetry readable
    hb = g.wait_heartbeat(lambda m: True)
    assert hb.get_msgbuf()[2] & mav.MAVLINK_IFLAG_SIGNED
    g.wait_msg("ATTITUDE")
    g.drain()
    g.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    g.mav.param_set_send(1, 1, b"FS_GCS_TIMEOUT", 9.0, mav.MAV_PARAM_TYPE_REAL32)
    g.mav.mission_count_send(1, 1, 1, 0)
    assert g.no_msg(["COMMAND_ACK", "PARAM_VALUE", "MISSION_REQUEST_INT"], duration=0.8)
    assert not v.commands.armed and v.params["FS_GCS_TIMEOUT"] == 5.0
    assert v.stats()["signing_rejected"] >= 3
    wrong = Gcs(v.port, sysid=253, key=bytes(32))         # a wrong key
    good = Gcs(v.port, sysid=252, key=key)
    try:
        wrong.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0,
                                    0, 0)
        assert wrong.no_msg("COMMAND_ACK", duration=0.5)
        assert v.stats()["bad_signature"] >= 1 and not v.commands.armed
        assert good.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        assert v.commands.armed
        assert good.set_param("FS_GCS_TIMEOUT", 9.0).param_value == 9.0
    finally:
        wrong.close()
        good.close()


# ---- 8. robustness --------------------------------------------------------------------------
def malformed_mavlink(rnd: random.Random, ok: bytes, i: int, mask) -> bytes:
    """The i-th datagram of a fuzz run, cycling through five kinds: random bytes, v2 magic +
    junk, a truncated copy of ``ok``, ``ok`` with one byte XORed by ``mask(rnd)`` (bad CRC or
    header), v1 magic + junk."""
    kind = i % 5
    if kind == 0:
        return rnd.randbytes(rnd.randint(1, 300))
    if kind == 1:
        return b"\xfd" + rnd.randbytes(rnd.randint(0, 60))
    if kind == 2:
        return ok[: rnd.randint(1, len(ok) - 1)]
    if kind == 3:
        b = bytearray(ok)
        k = rnd.randrange(1, len(b))
        b[k] ^= mask(rnd)
        return bytes(b)
    return b"\xfe" + rnd.randbytes(rnd.randint(5, 40))


def test_random_bytes_and_malformed_mavlink(make):
    v, fake, g, runner = make()
    rnd = random.Random(7)
    ok = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0,
                                          0, 0, 0, 0).pack(mav.MAVLink(None, 255, 190))
    for i in range(400):
        g.c.port.sendto(malformed_mavlink(rnd, ok, i, lambda r: 0xFF), ("127.0.0.1", v.port))
    time.sleep(0.3)
    assert runner.error is None and runner.thread.is_alive()
    assert v.stats()["bad_data"] > 100
    assert not v.commands.armed                            # no corrupted copy got through
    g.wait_heartbeat(lambda m: True)
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED


def test_poll_reads_a_bounded_number_and_does_not_block():
    v = MavlinkVehicle(MavlinkConfig(ORIGIN, url="udpin:127.0.0.1:0", max_rx_per_poll=50))
    s = __import__("socket").socket(2, 2)
    try:
        t0 = time.perf_counter()
        v.poll(0.0, good_state())                           # nothing waiting: returns
        assert time.perf_counter() - t0 < 0.05
        hb = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav.MAVLink(None, 255, 190))
        for _ in range(120):
            s.sendto(hb, ("127.0.0.1", v.port))
        time.sleep(0.1)
        v.poll(0.02, good_state())
        assert v.stats()["rx_datagrams"] == 50 and v.stats()["rx_budget_hits"] == 1
        v.poll(0.04)
        v.poll(0.06)
        assert v.stats()["rx_datagrams"] == 120
    finally:
        s.close()
        v.close()


def test_only_loopback_udpin_and_udpout():
    for url in ("udpin:0.0.0.0:14555", "udpbcast:127.255.255.255:14555",
                "udpout:10.1.2.3:14550", "udpout:127.0.0.1:0", "tcp:127.0.0.1:5760"):
        with pytest.raises(ValueError):
            MavlinkVehicle(MavlinkConfig(ORIGIN, url=url))
    with pytest.raises(ValueError):                       # any link, not only the first
        MavlinkVehicle(MavlinkConfig(ORIGIN, url="udpin:127.0.0.1:0",
                                     links=("udpout:192.168.1.10:14550",)))
