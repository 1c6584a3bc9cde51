"""MAVLink 2 signing that a forged packet cannot lock out (autopilot/process/mavlink/signing.py).

The bug this guards against: pymavlink's ``check_signature`` records a new stream's timestamp
before it verifies the hash, so ONE packet with a wrong key and a far-future timestamp, sent
with a ground station's system/component/link ids, made every genuine command of that station
go unanswered afterwards.

1. ``SigningGuard`` on packets packed by pymavlink itself (no socket): verify first, then
   record; replay; the one-minute rule for a new stream; streams keyed by (sys, comp, link).
2. The REAL autopilot process (plant + autopilot over zenoh, lockstep, ``--mavlink-key``, two
   links: ``udpin`` and ``udpout``), one module-scoped stack, every process stopped by PID in
   the fixture's teardown: the forged packet before the station connects and again during a
   signed exchange; a replayed signed ARM; an unsigned COMMAND_LONG on the second link.
Each station uses its own system id, so the tests do not share signing streams.
"""
from __future__ import annotations

import collections
import os
import socket
import time
from types import SimpleNamespace

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from autopilot.process.mavlink.signing import (NEW_STREAM_WINDOW, TICKS_PER_S, GuardedMAVLink,
                                       SigningGuard, signing_timestamp)
from autopilot.process.mavlink.vehicle import UNSIGNED_OK, write_signing_key
from tests.test_autopilot_mavlink import free_udp_port
from tests.test_autopilot_process_mavlink import (ARM, BY_NAME, CUSTOM, REL, SET_MODE, WP,
                                                  WALL_CLOCK_SPEEDUP, alive, arm_when_ready, armed,
                                                  start_stack)
from tests.test_mavlink_vehicle import Gcs

KEY = bytes(range(1, 33))
WRONG = bytes(32)
YEAR = 365 * 86400
ORIGIN = (41.185, -8.705)            # start_stack's --origin
NAN = float("nan")


def packed(msg, key: bytes | None, sysid: int = 250, compid: int = 190, link_id: int = 3,
           timestamp: int | None = None) -> bytes:
    """``msg`` as pymavlink packs and signs it (``timestamp`` in 10 µs units)."""
    m = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        sg = m.signing
        sg.secret_key, sg.sign_outgoing, sg.link_id = key, True, link_id
        sg.timestamp = signing_timestamp(time.time()) if timestamp is None else timestamp
    return bytes(msg.pack(m))


def arm_msg(p1: float = 1.0):
    return mav.MAVLink_command_long_message(1, 1, ARM, 0, p1, 0, 0, 0, 0, 0, 0)


def decode(parser: GuardedMAVLink, buf: bytes) -> str:
    """The type the vehicle's parser makes of one datagram ('BAD_DATA' if refused)."""
    parser.buf, parser.buf_index = bytearray(), 0
    parser.expected_length = mav.HEADER_LEN_V1 + 2
    return parser.parse_buffer(buf)[0].get_type()


# ---- 1. the guard ---------------------------------------------------------------------------
@pytest.fixture
def guard():
    c: collections.Counter[str] = collections.Counter()
    g = SigningGuard(KEY, UNSIGNED_OK, c, signing_timestamp(time.time()))
    return g, GuardedMAVLink(None, 1, 1, g, link_id=0), c


def test_a_forged_far_future_packet_changes_nothing(guard):
    g, parser, c = guard
    t0, now = g.timestamp, signing_timestamp(time.time())
    forged = packed(arm_msg(), WRONG, timestamp=now + 10 * YEAR * TICKS_PER_S)
    assert decode(parser, forged) == "BAD_DATA"
    assert g.streams == {} and g.timestamp == t0            # verified before recorded
    assert c["bad_signature"] == 1 and c["signing_rejected"] == 0
    assert decode(parser, packed(arm_msg(), KEY)) == "COMMAND_LONG"   # the genuine one
    assert c["good_signature"] == 1 and list(g.streams) == [(250, 190, 3)]


def test_replay_stale_new_streams_and_stream_keys(guard):
    g, parser, c = guard
    now = signing_timestamp(time.time())
    first = packed(arm_msg(), KEY, timestamp=now)
    assert decode(parser, first) == "COMMAND_LONG"
    assert decode(parser, first) == "BAD_DATA" and c["replayed"] == 1     # the same bytes
    assert decode(parser, packed(arm_msg(0), KEY, timestamp=now)) == "BAD_DATA"  # equal ts
    assert c["replayed"] == 2
    assert decode(parser, packed(arm_msg(0), KEY, timestamp=now + 1)) == "COMMAND_LONG"
    # the same station on another link id is another stream (its own timestamps)
    assert decode(parser, packed(arm_msg(), KEY, link_id=4, timestamp=now - 100)) == \
        "COMMAND_LONG"
    assert {(250, 190, 3), (250, 190, 4)} <= set(g.streams)
    # a new stream: at most one minute behind our timestamp
    late = packed(arm_msg(), KEY, sysid=251, timestamp=g.timestamp - NEW_STREAM_WINDOW - 1000)
    assert decode(parser, late) == "BAD_DATA" and c["stale_stream"] == 1
    assert (251, 190, 3) not in g.streams
    ok = packed(arm_msg(), KEY, sysid=251, timestamp=g.timestamp - NEW_STREAM_WINDOW + 1000)
    assert decode(parser, ok) == "COMMAND_LONG"
    # a genuine packet ahead of us moves our timestamp; the next send is after it
    ahead = g.timestamp + 5 * TICKS_PER_S
    assert decode(parser, packed(arm_msg(), KEY, sysid=252, timestamp=ahead)) == "COMMAND_LONG"
    assert g.timestamp == ahead
    parser.sync_timestamp()
    assert parser.signing.timestamp >= ahead


def test_unsigned_only_the_read_only_messages(guard):
    g, parser, c = guard
    assert decode(parser, packed(arm_msg(), None)) == "BAD_DATA"
    assert c["signing_rejected"] == 1
    hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, 8, 0, 0, 0, 3)
    assert decode(parser, packed(hb, None)) == "HEARTBEAT"
    assert c["signing_rejected"] == 1 and g.refused() == 1


# ---- 2. the real autopilot process ----------------------------------------------------------
class Station(Gcs):
    """A pymavlink ground station at any URL (``udpin:`` to listen for a udpout link), its
    signing link id chosen, not pymavlink's global counter; ``hello`` False: it sends nothing
    until asked."""

    def __init__(self, url: str, sysid: int, key: bytes | None = None, link_id: int = 0,
                 hello: bool = True) -> None:
        self.c = mavutil.mavlink_connection(url, source_system=sysid, source_component=190,
                                            dialect="common")
        if key is not None:
            self.c.setup_signing(key, sign_outgoing=True, link_id=link_id)
        self.mav = self.c.mav
        self.heartbeats = hello
        self._hb = 0.0
        if hello:
            self.heartbeat()

    def refused(self) -> int:
        """The vehicle's count of packets refused for a bad signature or a replay
        (SYS_STATUS errors_count4), from a SYS_STATUS sent after this call."""
        self.drain()
        return self.wait_msg("SYS_STATUS", timeout=3.0).errors_count4


@pytest.fixture(scope="module")
def signed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("signed")
    write_signing_key(tmp / "mavlink.key")
    key = (tmp / "mavlink.key").read_bytes()
    out_port = free_udp_port()
    st, port = start_stack(tmp, 1800.0, ["--mavlink-key", str(tmp / "mavlink.key"),
                                         "--mavlink", f"udpout:127.0.0.1:{out_port}"],
                           speedup=WALL_CLOCK_SPEEDUP)
    try:
        assert st.wait_log("autopilot", "MAVLink on udp", 90.0), st.log("autopilot")
        yield SimpleNamespace(st=st, port=port, out_port=out_port, key=key)
    finally:
        st.close()


def forge(sysid: int, link_id: int, msg, port: int) -> None:
    """``msg`` with a wrong key and a timestamp ten years ahead, with a station's ids."""
    now = signing_timestamp(time.time())
    buf = packed(msg, WRONG, sysid=sysid, link_id=link_id,
                 timestamp=now + 10 * YEAR * TICKS_PER_S)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(buf, ("127.0.0.1", port))


def test_forged_far_future_packet_cannot_lock_the_station_out(signed):
    sysid, link_id = 240, 5
    forge(sysid, link_id, arm_msg(), signed.port)          # before the station says anything
    time.sleep(0.5)
    s = Station(f"udpout:127.0.0.1:{signed.port}", sysid, signed.key, link_id)
    try:
        s.wait_heartbeat(lambda m: True, timeout=30.0)
        assert not armed(s.wait_heartbeat(lambda m: True))  # the forged ARM did nothing
        before = s.refused()
        assert before >= 1                                  # it was counted as a bad signature
        arm_when_ready(s, timeout=60.0)                     # COMMAND_ACK accepted, armed
        # again, in the middle of the signed exchange: a forged DISARM from the same ids
        forge(sysid, link_id, arm_msg(0.0), signed.port)
        time.sleep(0.3)
        assert s.refused() >= before + 1
        assert armed(s.wait_heartbeat(lambda m: True))
        lat, lon = (int(round(x * 1e7)) for x in ORIGIN)
        items = [(REL, WP, 0, 2.0, 0, NAN, lat, lon, -1.0),
                 (REL, WP, 0, 2.0, 0, NAN, lat + 900, lon, -2.0)]
        assert s.upload(items, timeout=5.0) == mav.MAV_MISSION_ACCEPTED
        assert s.command(SET_MODE, CUSTOM, BY_NAME["POSHOLD"]) == mav.MAV_RESULT_ACCEPTED
        s.wait_mode("POSHOLD")
        assert s.command(ARM, 0) == mav.MAV_RESULT_ACCEPTED
        s.wait_heartbeat(lambda m: not armed(m), what="disarmed")
        assert s.command(SET_MODE, CUSTOM, BY_NAME["MANUAL"]) == mav.MAV_RESULT_ACCEPTED
        alive(signed.st)
    finally:
        s.close()



def test_a_replayed_signed_arm_does_not_arm(signed):
    s = Station(f"udpout:127.0.0.1:{signed.port}", 241, signed.key, link_id=6)
    try:
        s.wait_heartbeat(lambda m: True, timeout=30.0)
        deadline = time.monotonic() + 60.0
        while True:                                         # capture the ARM that is accepted
            msg = s.mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
            s.drain()
            s.mav.send(msg)
            raw = bytes(msg.get_msgbuf())
            ack = s.wait_msg("COMMAND_ACK", lambda m: m.command == ARM)
            if ack.result == mav.MAV_RESULT_ACCEPTED:
                break
            assert time.monotonic() < deadline, "arming refused for 60 s"
            time.sleep(0.3)
        assert raw[2] & mav.MAVLINK_IFLAG_SIGNED
        s.wait_heartbeat(armed, what="armed")
        assert s.command(ARM, 0) == mav.MAV_RESULT_ACCEPTED
        s.wait_heartbeat(lambda m: not armed(m), what="disarmed")
        before = s.refused()
        s.drain()
        for _ in range(3):                                  # the captured bytes, again
            s.c.port.sendto(raw, ("127.0.0.1", signed.port))
            time.sleep(0.1)
        assert s.no_msg("COMMAND_ACK", lambda m: m.command == ARM, duration=1.0)
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            assert not armed(s.wait_heartbeat(lambda m: True)), "a replayed ARM armed it"
        assert s.refused() >= before + 3                    # counted as replayed
        arm_when_ready(s, timeout=10.0)                          # a fresh signed ARM still works
        assert s.command(ARM, 0) == mav.MAV_RESULT_ACCEPTED
        alive(signed.st)
    finally:
        s.close()


def test_unsigned_command_on_the_second_link_is_refused(signed):
    u = Station(f"udpin:127.0.0.1:{signed.out_port}", 242)     # the vehicle sends to it
    try:
        hb = u.wait_heartbeat(lambda m: True, timeout=30.0)    # telemetry readable, signed
        assert hb.get_msgbuf()[2] & mav.MAVLINK_IFLAG_SIGNED
        assert hb.get_msgbuf()[-13] == 1                       # the second link's link id
        u.wait_msg("ATTITUDE", timeout=3.0)
        rejected = u.wait_msg("SYS_STATUS").errors_count1      # signing_rejected so far
        u.drain()
        for _ in range(3):
            u.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
            u.mav.command_long_send(1, 1, SET_MODE, 0, CUSTOM, BY_NAME["POSHOLD"], 0, 0, 0,
                                    0, 0)
            time.sleep(0.1)
        assert u.no_msg("COMMAND_ACK", duration=1.0)
        hb = u.wait_heartbeat(lambda m: True)
        assert not armed(hb) and hb.custom_mode != BY_NAME["POSHOLD"]
        assert u.wait_msg("SYS_STATUS").errors_count1 >= rejected + 6
        u.c.setup_signing(signed.key, sign_outgoing=True, link_id=0)   # now with the key
        arm_when_ready(u, timeout=30.0)
        assert u.command(ARM, 0) == mav.MAV_RESULT_ACCEPTED
        alive(signed.st)
    finally:
        u.close()
