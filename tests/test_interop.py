"""Real ground-station clients against the vehicle side, on loopback only.

- MAVSDK (``mavsdk`` 4.x, the native binding: no mavsdk_server) flies a mission on the real
  autopilot process (lockstep against the real plant): connect, telemetry, mission upload,
  arm, start_mission, progress to complete.
- MAVProxy, headless (``--no-state``, a short module list without ``terrain``, no
  ``--daemon``), drives the real autopilot process through its stdin, one command after the
  confirmation of the one before: ``wp load``, ``mode AUTO``, ``arm throttle``, ``wp list``,
  ``param show`` / ``param set``. A pymavlink listener on MAVProxy's ``--out`` port sees the
  vehicle's own HEARTBEATs (custom_mode 3 = AUTO).
- MAVProxy with ``--master=udpin``, the form a GCS listens with: the vehicle must then send
  first, to its configured ``peers`` (a MavlinkVehicle in a thread with a kinematic stand-in,
  ``tests/interop_helpers.py``: the autopilot process has no flag for peers).

Who sends first: the vehicle listens (udpin), so a client either sends to it (MAVSDK
``udpout://``, MAVProxy ``--master=udpout:``; both send GCS HEARTBEATs at once) or listens
itself and is named a peer. Every process started here is stopped by PID in a ``finally``.
"""
from __future__ import annotations

import asyncio
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink import mavutil

from tests.interop_helpers import (ORIGIN, LineReader, VehicleThread, free_udp_port,
                                   stop_process)
from tests.test_autopilot_mavlink import mavlink_stack
from tests.test_autopilot_process_mavlink import SPEEDUP
from auv.vehicle.geo import geodetic_to_ned, ned_to_geodetic

ML = mavutil.mavlink
MODULES = "log,wp,param,mode,cmdlong,misc,arm,output"     # MAVProxy's default has terrain


def geo(n: float, e: float, depth: float) -> tuple[float, float, float]:
    lat, lon, alt = ned_to_geodetic(n, e, depth, ORIGIN)
    return float(lat), float(lon), float(alt)


@pytest.fixture
def autopilot(tmp_path):
    """The real plant and autopilot processes (lockstep, paced at SPEEDUP x real time),
    MAVLink on a free loopback port. Flat out (about 30x) the vehicle, unarmed at 5 m, drifted
    2.5 m and rose 3 m in the vehicle time a loaded machine's MAVSDK took to connect, and the
    start position check failed once in CI; paced, a second of the client's is 5 s of it."""
    with mavlink_stack(tmp_path, ORIGIN, speedup=SPEEDUP) as (st, port):
        yield st, port


# ---- MAVSDK ---------------------------------------------------------------------------------
async def _first(gen, timeout: float, what: str):
    async def take():
        async for x in gen:
            return x
    try:
        return await asyncio.wait_for(take(), timeout)
    except asyncio.TimeoutError:
        raise AssertionError(f"no {what} within {timeout:g} s") from None


async def _mavsdk_mission(port: int, points: list[tuple[float, float, float]]) -> dict:
    from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk, Vehicle
    from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    out: dict = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpout://127.0.0.1:{port}")     # we send first
        system = await sdk.first_autopilot(timeout_s=15.0)
        assert system is not None, "MAVSDK found no autopilot within 15 s"
        assert await system.is_connected()
        out["autopilot"], out["vehicle"] = await system.autopilot_type(), await system.vehicle_type()
        assert out["autopilot"] == Autopilot.GENERIC and out["vehicle"] == Vehicle.SUBMARINE, out
        tel, mission, action = TelemetryAsync(system), MissionAsync(system), ActionAsync(system)
        pos = await _first(tel.subscribe_position(), 10.0, "position")
        att = await _first(tel.subscribe_attitude_euler(), 10.0, "attitude")
        out["start"] = (pos.latitude_deg, pos.longitude_deg, pos.relative_altitude_m)
        assert math.isfinite(att.yaw_deg) and math.isfinite(att.pitch_deg)

        items = [MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=alt,
                             speed_m_s=1.0, is_fly_through=True, acceptance_radius_m=2.0)
                 for lat, lon, alt in points]
        await asyncio.wait_for(mission.upload_mission(MissionPlan(items)), 15.0)
        down = await asyncio.wait_for(mission.download_mission(), 15.0)
        out["downloaded"] = [(i.latitude_deg, i.longitude_deg, i.relative_altitude_m)
                             for i in down.mission_items]

        deadline = time.monotonic() + 30.0          # pre-arm: the observer needs t > 2 s
        while True:
            try:
                await asyncio.wait_for(action.arm(), 10.0)
                break
            except ActionError as exc:
                assert time.monotonic() < deadline, f"arming refused for 30 s: {exc}"
                await asyncio.sleep(0.5)
        assert await _first(tel.subscribe_armed(), 5.0, "armed state") is True
        await asyncio.wait_for(tel.set_rate_position(20.0), 10.0)  # SET_MESSAGE_INTERVAL
        track: list = []

        async def record():
            async for p in tel.subscribe_position():
                track.append((p.latitude_deg, p.longitude_deg, p.relative_altitude_m))
        recorder = asyncio.create_task(record())
        await asyncio.wait_for(mission.start_mission(), 10.0)      # DO_SET_MODE [129, 4, 4]

        async def progress():
            seen = []
            async for p in mission.subscribe_mission_progress():
                seen.append((p.current, p.total))
                if p.total == len(points) and p.current == p.total:
                    return seen
        try:
            out["progress"] = await asyncio.wait_for(progress(), 60.0)
        except asyncio.TimeoutError:
            raise AssertionError("MAVSDK's mission progress did not reach the end in 60 s")
        finally:
            recorder.cancel()
        out["track"] = track
        out["finished"] = await asyncio.wait_for(mission.is_mission_finished(), 5.0)
    return out


def test_mavsdk_flies_a_mission_on_the_autopilot_process(autopilot):
    pytest.importorskip("mavsdk", reason="mavsdk 4.x is not installed (pip install mavsdk)")
    _, port = autopilot
    points = [geo(12.0, 0.0, 5.0), geo(12.0, 12.0, 6.0), geo(0.0, 12.0, 5.0)]
    out = asyncio.run(asyncio.wait_for(_mavsdk_mission(port, points), 120.0))
    # started where the plant started: 5 m down at the origin
    n, e, d = geodetic_to_ned(*out["start"], ORIGIN)
    assert math.hypot(n, e) < 1.5 and abs(d - 5.0) < 1.0, out["start"]
    # the mission came back as sent (MAVSDK folds its DO_CHANGE_SPEED items back in)
    assert len(out["downloaded"]) == len(points)
    for got, want in zip(out["downloaded"], points):
        assert got[0] == pytest.approx(want[0], abs=2e-7)
        assert got[1] == pytest.approx(want[1], abs=2e-7)
        assert got[2] == pytest.approx(want[2], abs=1e-3)
    assert out["progress"][-1] == (3, 3) and out["finished"] is True, out
    # and the vehicle really went to each point (positions at 20 Hz, as MAVSDK asked): closest
    # approach within the 2 m acceptance radius (WPNAV_RADIUS) + 1 m (samples, estimate error)
    track = geodetic_to_ned(*np.array(out["track"]).T, ORIGIN)
    assert len(track) > 20, len(track)
    for want in points:
        closest = np.linalg.norm(track - geodetic_to_ned(*want, ORIGIN), axis=1).min()
        assert closest < 5.0, (want, closest)   # 2 m radius, or passed the normal plane (guidance)


# ---- MAVProxy -------------------------------------------------------------------------------
class MavProxy:
    """``python -m MAVProxy.mavproxy`` headless, commands on a stdin pipe, stdout read by a
    thread. HOME is a fresh directory, so no ~/.mavinit.scr of this machine is run."""

    def __init__(self, master: str, home, out_port: int | None = None) -> None:
        pytest.importorskip("MAVProxy", reason="MAVProxy is not installed "
                                               "(pip install --no-deps MAVProxy pyserial)")
        home.mkdir(exist_ok=True)
        cmd = [sys.executable, "-u", "-m", "MAVProxy.mavproxy", f"--master={master}",
               "--no-state", f"--default-modules={MODULES}", "--source-system=255"]
        if out_port is not None:
            cmd.append(f"--out=udpout:127.0.0.1:{out_port}")
        env = dict(os.environ, HOME=str(home), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, env=env,
                                     start_new_session=True)
        self.out = LineReader(self.proc)

    def send(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float = 10.0, what: str = ""):
        return self.out.expect(pattern, timeout, what)

    def close(self) -> None:
        try:
            if self.proc.poll() is None and self.proc.stdin:
                self.proc.stdin.close()             # EOF: MAVProxy's input loop stops
        except OSError:
            pass
        stop_process(self.proc)


def write_wpl(path, home: tuple, points: list[tuple]) -> None:
    """QGC WPL 110, written here by hand from the format (not by auv.scenario.missions)."""
    rows = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{home[0]:.8f}\t{home[1]:.8f}\t0\t1"]
    for i, (lat, lon, alt) in enumerate(points, start=1):
        rows.append(f"{i}\t0\t3\t16\t0\t2\t0\t0\t{lat:.8f}\t{lon:.8f}\t{alt:.3f}\t1")
    path.write_text("\n".join(rows) + "\n")


class Listener:
    """A pymavlink ``udpin`` socket on MAVProxy's ``--out`` port. Every read notes the
    vehicle's MISSION_ITEM_REACHED, so none is lost while waiting for something else."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
        self.reached: set[int] = set()

    def wait(self, kind: str, cond, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.conn.recv_match(blocking=True, timeout=0.2)
            if m is None or m.get_srcSystem() != 1:
                continue
            if m.get_type() == "MISSION_ITEM_REACHED":
                self.reached.add(m.seq)
            if m.get_type() == kind and cond(m):
                return m
        raise AssertionError(f"no vehicle {kind} {what} within {timeout:g} s")

    def close(self) -> None:
        self.conn.close()


def test_mavproxy_drives_the_autopilot_process_from_its_stdin(autopilot, tmp_path):
    _, port = autopilot
    points = [geo(10.0, 0.0, 4.0), geo(10.0, 10.0, 5.0)]
    wpl = tmp_path / "dive.waypoints"
    write_wpl(wpl, (ORIGIN.lat, ORIGIN.lon), points)
    out_port = free_udp_port()
    listen = Listener(out_port)
    mp = None
    try:
        # udpout: MAVProxy sends its HEARTBEAT first, so the listening vehicle learns it
        mp = MavProxy(f"udpout:127.0.0.1:{port}", tmp_path / "home", out_port)
        mp.expect(r"Detected vehicle 1:1", 30.0)
        mp.expect(r"Mode MANUAL", 10.0)                  # ArduSub names from MAV_TYPE_SUBMARINE
        hb = listen.wait("HEARTBEAT", lambda m: True, 10.0, "through --out")
        assert hb.type == ML.MAV_TYPE_SUBMARINE and hb.custom_mode == 19

        mp.send(f"wp load {wpl}")
        mp.expect(r"Sent all 3 waypoints", 15.0)
        mp.expect(r"Mission: 3 items", 10.0, "the vehicle's STATUSTEXT for the upload")

        mp.send("mode AUTO")                             # DO_SET_MODE [1, 3]
        mp.expect(r"Mode AUTO", 10.0)
        listen.wait("HEARTBEAT", lambda m: m.custom_mode == 3, 10.0, "in AUTO (custom_mode 3)")

        deadline = time.monotonic() + 30.0               # pre-arm: observer needs t > 2 s
        while True:
            mp.send("arm throttle")
            m = mp.expect(r"AP: (Armed|PreArm.*)", 10.0, "Armed or PreArm")
            if m.group(1) == "Armed":
                break
            assert time.monotonic() < deadline, "arming refused for 30 s"
            time.sleep(0.5)
        listen.wait("HEARTBEAT", lambda m: m.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED, 10.0,
                    "armed")

        mp.send("wp list")
        got = []
        for _ in range(3):
            m = mp.expect(r"^16 (\d+) (-?[\d.]+) (-?[\d.]+) (-?[\d.]+) ", 15.0, "a wp list row")
            got.append((int(m.group(1)), float(m.group(2)), float(m.group(3)),
                        float(m.group(4))))
        assert got[0][1:3] == pytest.approx((ORIGIN.lat, ORIGIN.lon), abs=1e-6)
        for (frame, lat, lon, alt), want in zip(got[1:], points):
            assert frame == 3
            assert (lat, lon) == pytest.approx(want[:2], abs=2e-7) and alt == pytest.approx(want[2])

        mp.out.seen_or_expect(r"Received \d+ parameters", 15.0, "the parameter download")
        mp.send("param show FS_GCS_TIMEOUT")
        m = mp.expect(r"FS_GCS_TIMEOUT\s+(-?[\d.]+)", 10.0)
        assert float(m.group(1)) == pytest.approx(5.0)
        mp.send("param set FS_GCS_TIMEOUT 10")            # sent from MAVProxy's idle task,
        deadline = time.monotonic() + 10.0                 # and it prints nothing: poll show
        while True:
            mp.send("param show FS_GCS_TIMEOUT")
            m = mp.expect(r"FS_GCS_TIMEOUT\s+(-?[\d.]+)", 10.0)
            if float(m.group(1)) == 10.0:
                break
            assert time.monotonic() < deadline, "FS_GCS_TIMEOUT still not 10 after 10 s"
            time.sleep(0.3)
        mp.send("param fetch FS_GCS_TIMEOUT")              # PARAM_REQUEST_READ: what is stored
        mp.expect(r"FS_GCS_TIMEOUT = 10\.0", 10.0, "the changed value read back")
        mp.send("param set FS_GCS_TIMEOUT 1000")          # out of range: refused, said why
        mp.expect(r"AP: FS_GCS_TIMEOUT = 1000 refused: range \[0\.5, 120\]", 10.0)

        # the mission MAVProxy sent is flown: item 0 is a waypoint here (MAVSDK/PX4 convention,
        # see mission_protocol), so the vehicle surfaces at the origin, then dives to 1 and 2
        if 2 not in listen.reached:
            listen.wait("MISSION_ITEM_REACHED", lambda m: m.seq == 2, 60.0, "for item 2")
        assert listen.reached == {0, 1, 2}, (listen.reached, mp.out.tail())
        assert mp.proc.poll() is None, "MAVProxy exited:\n" + mp.out.tail()
    finally:
        if mp is not None:
            mp.close()
        listen.close()


def test_mavproxy_listening_with_udpin_hears_the_vehicle_through_its_peers(tmp_path):
    """``--master=udpin``: MAVProxy waits for the vehicle to send first; the vehicle sends its
    telemetry to its configured peer, and MAVProxy answers from that address."""
    mp_port = free_udp_port()
    vt = VehicleThread(peers=(("127.0.0.1", mp_port),), stream_rates={"HEARTBEAT": 5.0})
    mp = None
    try:
        mp = MavProxy(f"udpin:127.0.0.1:{mp_port}", tmp_path / "home")
        mp.expect(r"Detected vehicle 1:1", 30.0)
        mp.out.seen_or_expect(r"Received \d+ parameters", 15.0, "the parameter download")
        mp.send("param show FS_GCS_TIMEOUT")
        m = mp.expect(r"FS_GCS_TIMEOUT\s+(-?[\d.]+)", 10.0)
        assert float(m.group(1)) == pytest.approx(5.0)
        mp.send("mode POSHOLD")
        mp.expect(r"Mode POSHOLD", 10.0)
        assert vt.v.commands.mode == 16                   # POSHOLD (ArduSub number)
    finally:
        if mp is not None:
            mp.close()
        vt.close()
    assert vt.error is None, f"poll() raised {vt.error!r}"


def test_a_peer_that_is_also_a_client_gets_each_message_once():
    """Regression: telemetry went to (*clients, *peers), so a peer that had also sent to the
    vehicle received every message twice (MAVProxy with --master=udpin is such a peer)."""
    port = free_udp_port()
    peer = Listener(port)
    conn = peer.conn
    vt = VehicleThread(peers=(("127.0.0.1", port),), stream_rates={"HEARTBEAT": 20.0})
    try:
        peer.wait("HEARTBEAT", lambda m: True, 5.0, "to the peer")
        conn.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # a client
        deadline = time.monotonic() + 5.0
        while not vt.v.clients() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert vt.v.clients(), "the vehicle did not hear the peer"
        seqs = []
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
            if m is not None and m.get_srcSystem() == 1:
                seqs.append(m.get_seq())
        assert len(seqs) >= 10 and len(seqs) == len(set(seqs)), seqs
    finally:
        vt.close()
        peer.close()
    assert vt.error is None, f"poll() raised {vt.error!r}"


def test_do_items_after_a_reached_item_count_as_done():
    """MAVSDK sends WP, DO_CHANGE_SPEED, WP, DO_CHANGE_SPEED, ...: the mission is finished for
    it only when the last (speed) item is reported reached; a DO_* item takes no time."""
    from autopilot.process.mavlink.mission_protocol import done_through
    from auv.vehicle.mission import DO_CHANGE_SPEED, NAV_RETURN_TO_LAUNCH, NAV_WAYPOINT, MissionItem
    cmds = [NAV_WAYPOINT, DO_CHANGE_SPEED, NAV_WAYPOINT, DO_CHANGE_SPEED, DO_CHANGE_SPEED,
            NAV_RETURN_TO_LAUNCH, NAV_WAYPOINT, DO_CHANGE_SPEED]
    items = [MissionItem(seq=i, command=c) for i, c in enumerate(cmds)]
    assert [done_through(items, k) for k in (-1, 0, 1, 2, 5, 6, 7)] == [-1, 1, 1, 4, 5, 7, 7]
    assert done_through([], 0) == 0 and done_through(items[:1], 0) == 0
