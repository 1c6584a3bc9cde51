"""One message each way per lockstep tick (issue 15): the tick payload that carries its
samples, the fast codecs (checked against the byte codec's checks and cantools' own frames),
the inbox that wakes on the tick only, the CAN burst writer (checked against
python-can-remote's own reader), and the floor of a tick (auv/bus/pingpong.py).

Processes and the CAN server a test starts are stopped by PID, also when it fails."""
from __future__ import annotations

import dataclasses
import socket
import threading
import time

import numpy as np
import pytest

from auv.bus import wire
from auv.bus.can_codec import CanCodec
from auv.bus.can_transport import CanTransport, LoopbackCanServer, remote_writer
from auv.bus.inbox import Inbox
from auv.bus.transport import TransportConfig
from auv.hil.launcher import free_port
from tests.test_can import ALL, random_message
from auv.vehicle.messages import BeaconFix, DepthSample, InsSample, PlantState, ThrusterCommand


def ins(t: float, x: float = 0.1) -> InsSample:
    return InsSample(t, 0.0, np.array([x, -x, 2 * x]), np.array([0.01, 0.02, -0.03]),
                     np.array([1.0, 0.1, -0.2]), np.array([10.0, -20.0, 5.0]))


def tick(t: float, k: int, n_ins: int = 1, n_depth: int = 0) -> wire.Tick:
    return wire.Tick(t=t, tick=k, n_ins=n_ins, n_depth=n_depth, n_beacon=0)


def fields_equal(a, b) -> bool:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not (isinstance(x, np.ndarray) and isinstance(y, np.ndarray) and x.dtype == y.dtype
                    and x.shape == y.shape and np.array_equal(x, y)
                    and x.flags.writeable == y.flags.writeable):
                return False
        elif type(x) is not type(y) or x != y:
            return False
    return True


# -- the byte codec ------------------------------------------------------------------------
def test_decoded_messages_are_what_their_constructor_makes(rng):
    """The decoder assembles frozen messages without running __init__ again: the objects are
    the constructor's own (types, values, read-only float64 arrays), for every kind."""
    c = wire.Codec(vehicle=2, n_thr=4)
    msgs = [ins(1.0), DepthSample(2.0, 0.0, 3.5), BeaconFix(3.0, 0.0, rng.normal(size=3), 0.3),
            ThrusterCommand(0.04, 7, rng.normal(size=4) * 20), tick(0.02, 1, 4, 1),
            wire.Control(1.5, 2, 1, pid=42),
            PlantState(0.5, rng.normal(size=3), np.array([1.0, 0, 0, 0]), rng.normal(size=3),
                       rng.normal(size=6), rng.normal(size=4), rng.normal(size=6), rng.normal(size=6))]
    for seq, m in enumerate(msgs, 1):
        got = c.decode(c.encode(m, seq), t_arrival=9.0, expect=m.kind)
        made = {f.name: getattr(got, f.name) for f in dataclasses.fields(got)}
        ref = type(m)(**made)                     # the constructor, from the decoded values
        assert type(got) is type(m) and fields_equal(got, ref), m.kind
        assert wire.values(got, wire.SPECS[m.kind]) == wire.values(m, wire.SPECS[m.kind])


def test_a_tick_payload_carries_its_samples_with_their_own_numbers_and_counters():
    c = wire.Codec()
    box = Inbox(c, clock=lambda: 5.0)
    payload = c.encode_many([(ins(0.98), 7), (DepthSample(0.99, 0.0, 4.0), 2), (tick(1.0, 50, 7, 2), 51)])
    assert len(payload) == sum(wire.layout(k, 4).size for k in ("ins", "depth", "tick"))
    assert box.put("tick", payload)
    got = box.drain()
    assert [(m.kind, m.seq) for m in got] == [("ins", 7), ("depth", 2), ("tick", 51)]
    assert got[0].t_avail == 5.0 and np.array_equal(got[0].euler, ins(0.98).euler)
    assert box.counters() == {"depth": {"ok": 1}, "ins": {"ok": 1}, "tick": {"ok": 1}}
    # a plain tick (no samples) is still a tick payload
    assert box.put("tick", c.encode(tick(1.02, 51, 7, 2), 52)) and box.drain()[0].tick == 51


@pytest.mark.parametrize("case,counts", [
    ("nan_in_depth", {"ins": {"ok": 1}, "depth": {"nonfinite": 1}, "tick": {"ok": 1}}),
    ("other_vehicle_ins", {"ins": {"vehicle": 1}, "depth": {"ok": 1}, "tick": {"ok": 1}}),
    ("out_of_range_tick", {"ins": {"ok": 1}, "depth": {"ok": 1}, "tick": {"range": 1}}),
    ("truncated", {"ins": {"ok": 1}, "depth": {"ok": 1}, "tick": {"size": 1}}),
    ("trailing_bytes", {"ins": {"ok": 1}, "depth": {"ok": 1}, "tick": {"ok": 1, "size": 1}}),
    ("no_tick", {"ins": {"ok": 1}, "depth": {"ok": 1}, "tick": {"size": 1}}),
    ("thrusters_inside", {"ins": {"ok": 1}, "tick": {"type": 1}}),
    ("garbage_first", {"tick": {"version": 1}}),
])
def test_bad_messages_in_a_tick_payload_are_counted_under_their_kind(case, counts):
    c = wire.Codec()
    other = wire.Codec(vehicle=3)
    parts = [c.encode(ins(0.98), 1), c.encode(DepthSample(0.99, 0.0, 4.0), 1), c.encode(tick(1.0, 50), 1)]
    if case == "nan_in_depth":
        b = bytearray(parts[1])
        b[16:24] = np.array([np.nan]).tobytes()
        parts[1] = bytes(b)
    elif case == "other_vehicle_ins":
        parts[0] = other.encode(ins(0.98), 1)
    elif case == "out_of_range_tick":
        b = bytearray(parts[2])
        b[16 + 8 * 6:16 + 8 * 7] = np.array([2.0]).tobytes()          # final = 2
        parts[2] = bytes(b)
    elif case == "truncated":
        parts[2] = parts[2][:-3]
    elif case == "trailing_bytes":
        parts.append(b"\0\0")
    elif case == "no_tick":
        parts = parts[:2]
    elif case == "thrusters_inside":
        parts[1] = c.encode(ThrusterCommand(0.9, 3, np.zeros(4)), 1)
    elif case == "garbage_first":
        parts[0] = b"\x09" + parts[0][1:]
    box = Inbox(c, clock=lambda: 1.0)
    box.put("tick", b"".join(parts))
    assert {k: {r: n for r, n in v.items() if n} for k, v in box.counters().items()} == counts
    assert len(box.drain()) == sum(v.get("ok", 0) for v in counts.values())


def test_random_corruption_of_tick_payloads_is_counted_never_raised(rng):
    c = wire.Codec()
    good = c.encode_many([(ins(0.98), 1), (DepthSample(0.99, 0.0, 4.0), 1), (tick(1.0, 50), 1)])
    box = Inbox(c, clock=lambda: 1.0)
    n = 2000
    for i in range(n):
        b = bytearray(good)
        for _ in range(int(rng.integers(1, 6))):
            b[int(rng.integers(len(b)))] = int(rng.integers(256))
        cut = int(rng.integers(len(b) + 1)) if rng.random() < 0.3 else len(b)
        box.put("tick", bytes(b[:cut]))
    cnt = box.counters()
    assert sum(sum(v.values()) for v in cnt.values()) >= n          # each payload counted
    assert set(cnt) <= {"ins", "depth", "tick", "beacon", "gnss", "power"}
    for m in box.drain():                                             # what passed is valid
        assert m.kind in ("ins", "depth", "tick", "beacon", "gnss", "power")


def drain_while(box: Inbox, feed, timeout: float = 5.0) -> tuple[list, float]:
    """``box.drain(timeout)`` while a thread runs ``feed``: (messages, s waited); the thread
    is joined, also when the drain fails."""
    th = threading.Thread(target=feed)
    t0 = time.monotonic()
    th.start()
    try:
        got = box.drain(timeout=timeout)
        return got, time.monotonic() - t0
    finally:
        th.join()


def test_inbox_with_wake_on_waits_for_the_tick_not_for_the_samples_before_it():
    c = wire.Codec()
    for wake_on, early in ((("tick",), False), (None, True)):
        box = Inbox(c, wake_on=wake_on)

        def feed():
            box.put("ins", c.encode(ins(0.98), 1))
            time.sleep(0.3)
            box.put("tick", c.encode(tick(1.0, 50), 1))

        got, waited = drain_while(box, feed)
        if early:                     # any message ends the wait: the sample alone
            assert [m.kind for m in got] == ["ins"] and waited < 0.25, waited
        else:                         # the tick ends it, and everything queued comes with it
            assert [m.kind for m in got] == ["ins", "tick"] and 0.25 <= waited < 3.0, waited
    box = Inbox(c, wake_on=("tick",))
    box.put("ins", c.encode(ins(0.98), 1))
    t0 = time.monotonic()
    assert [m.kind for m in box.drain(timeout=0.2)] == ["ins"]       # no tick: at the timeout
    assert 0.15 < time.monotonic() - t0 < 2.0


def test_a_spinning_wait_returns_what_comes_during_the_spin_and_sleeps_after_it():
    """``spin_s``: a wait polls that long, then sleeps as before; the tick that comes while it
    polls (or after, while it sleeps) ends the wait with the samples before it; a wait that
    polled all of it is counted as a miss; a drain without a timeout never polls."""
    c = wire.Codec()
    box = Inbox(c, wake_on=("tick",))
    box.spin_s = 0.5

    def feed(delay: float, t: float, k: int):
        time.sleep(delay)
        box.put("ins", c.encode(ins(t - 0.02), k))
        box.put("tick", c.encode(tick(t, k), k))

    for delay, t, k, spun, missed in ((0.01, 1.0, 1, 1, 0), (0.7, 2.0, 2, 1, 1)):
        got, waited = drain_while(box, lambda: feed(delay, t, k))
        assert [m.kind for m in got] == ["ins", "tick"] and delay <= waited < delay + 2.0, waited
        assert (box.spins, box.spin_misses) == (spun, missed)
    t0 = time.monotonic()
    assert box.drain(timeout=0.05) == [] and (box.spins, box.spin_misses) == (1, 2)
    assert 0.04 < time.monotonic() - t0 < 1.0          # the timeout bounds the poll too
    assert box.drain() == [] and (box.spins, box.spin_misses) == (1, 2)    # no wait: no poll


def test_the_default_spin_needs_four_cpus():
    from auv.bus.inbox import spin_default
    assert spin_default(1) == spin_default(2) == spin_default(3) == 0.0
    assert spin_default(4) == spin_default(64) == 200.0 and spin_default(8, 50.0) == 50.0


# -- the CAN codec: cantools is the reference ----------------------------------------------
@pytest.mark.parametrize("n_thr", [3, 4, 8])
def test_fast_can_frames_are_cantools_own_for_every_message(rng, n_thr):
    codec = CanCodec(n_thr=n_thr)
    for kind in ALL:
        for i in range(60):
            m = random_message(kind, rng, n_thr, edge=("lo", "hi", None)[i % 3] if i < 6 else None)
            seq = int(rng.integers(0, 2 ** 20))
            fast, ref = codec.encode(m, seq), codec.encode_cantools(m, seq)
            assert fast == ref, (kind, m)
            dbc = codec.dbc_msg[kind]
            packer = codec.packers[kind]
            for part, (_, data) in enumerate(fast):
                want = dbc.decode(data, decode_choices=False)
                for k in ("MUX", "ROLL", "SEQ"):
                    want.pop(k, None)
                got = packer.unpack(part, data)
                mine = {s.name for s in LAYOUT_SIGNALS(kind, part)}
                assert got == {k: v for k, v in want.items() if k in mine}, (kind, part)
                assert all(type(got[k]) is type(want[k]) for k in got)
        for part in range(codec.parts[kind]):                   # any bits: still cantools' values
            for _ in range(40):
                data = bytearray(rng.bytes(8))
                if packer.multiplexed:
                    data[0] = (data[0] & 0xF0) | part
                want = dbc.decode(bytes(data), decode_choices=False)
                got = packer.unpack(part, bytes(data))
                assert got == {k: want[k] for k in got}, (kind, part)


def LAYOUT_SIGNALS(kind, part):
    from auv.bus.can_layout import LAYOUT
    return LAYOUT[kind].parts[part]


# -- the CAN burst writer ------------------------------------------------------------------
def test_burst_writer_frames_are_what_python_can_remote_reads():
    """The writer's bytes, parsed by python-can-remote's own server-side reader (the
    websocket and binary message code the server runs), give back the same frames."""
    import can
    from can_remote.client import RemoteBus
    from can_remote.protocol import RemoteProtocolBase
    from can_remote.websocket import WebSocket

    a, b = socket.socketpair()
    try:
        client_ws = WebSocket(None, "can.binary+json.v1", sock=a)
        client_ws.mask = True                     # a client masks what it sends
        bus = RemoteBus.__new__(RemoteBus)        # the client bus without a connection
        bus.remote_protocol = RemoteProtocolBase(client_ws)
        write = remote_writer(bus)
        assert write is not None
        rng = np.random.default_rng(5)
        frames = [(int(rng.integers(0, 0x800)), rng.bytes(int(rng.integers(0, 9)))) for _ in range(200)]
        write(frames)
        server = RemoteProtocolBase(WebSocket(None, "can.binary+json.v1", sock=b))
        for fid, data in frames:
            m = server.recv(timeout=2.0)
            assert isinstance(m, can.Message)
            assert (m.arbitration_id, bytes(m.data), m.dlc, m.is_extended_id, m.is_remote_frame) == \
                (fid, data, len(data), False, False)
    finally:
        a.close()
        b.close()
    assert remote_writer(can.Bus(interface="virtual", channel="x")) is None   # other buses: send()


@pytest.fixture(scope="module")
def can_server(tmp_path_factory):
    srv = LoopbackCanServer(log_path=str(tmp_path_factory.mktemp("can") / "can_remote.log"))
    try:
        yield srv
    finally:
        srv.stop()
        assert srv.proc.poll() is not None


def test_a_tick_and_its_samples_cross_the_can_server_as_one_burst_and_one_wait(can_server):
    cfg = TransportConfig(kind="can", can_channel=can_server.url)
    plant = CanTransport(cfg, ["thrusters"], Inbox(wire.Codec()))
    auto = CanTransport(cfg, ["ins", "depth", "tick"], Inbox(wire.Codec(), wake_on=("tick",)))
    try:
        time.sleep(0.3)
        plant.publish(ins(0.5))                                       # seq 1, one by one
        plant.publish_batch([ins(0.98), DepthSample(0.99, 0.0, 4.0), tick(1.0, 50, 2, 1)])
        got: list = []
        deadline = time.monotonic() + 10
        while not any(m.kind == "tick" for m in got) and time.monotonic() < deadline:
            got += auto.inbox.drain(timeout=1.0)
        assert [(m.kind, m.seq) for m in got] == [("ins", 1), ("ins", 2), ("depth", 1), ("tick", 1)]
        assert got[2].depth == pytest.approx(4.0, abs=5e-4) and got[3].tick == 50
        with pytest.raises(Exception, match="CAN range"):             # one does not fit: the rest goes
            plant.publish_batch([DepthSample(1.01, 0.0, 1e5), tick(1.02, 51, 2, 2)])
        later: list = []
        deadline = time.monotonic() + 10
        while not later and time.monotonic() < deadline:
            later += auto.inbox.drain(timeout=1.0)
        assert [(m.kind, m.tick) for m in later] == [("tick", 51)]
    finally:
        plant.close()
        auto.close()


# -- zenoh -----------------------------------------------------------------------------------
def test_a_tick_and_its_samples_cross_zenoh_as_one_payload():
    from auv.bus.zenoh_transport import ZenohTransport
    ep = f"tcp/127.0.0.1:{free_port()}"
    plant = ZenohTransport(TransportConfig(endpoint=ep, listen=True), ["thrusters"], Inbox(wire.Codec()))
    auto = None
    try:
        auto = ZenohTransport(TransportConfig(endpoint=ep), ["ins", "depth", "tick"],
                              Inbox(wire.Codec(), wake_on=("tick",)))
        got: list = []
        deadline = time.monotonic() + 20
        k = 0
        while not got and time.monotonic() < deadline:               # until the routes are up
            plant.publish_batch([ins(0.02 * k + 0.01), tick(0.02 * k + 0.02, k)])
            k += 1
            got = auto.inbox.drain(timeout=0.3)
        assert [m.kind for m in got] == ["ins", "tick"] and got[0].seq == got[1].seq == k
        n_sent = k
        plant.publish_batch([DepthSample(5.0, 0.0, 4.0), ins(5.0), tick(5.02, 999, n_sent + 1, 1)])
        more = auto.inbox.drain(timeout=5.0)
        assert [(m.kind, m.seq) for m in more] == [("depth", 1), ("ins", n_sent + 1), ("tick", n_sent + 1)]
        plant.publish_batch([ins(6.0), DepthSample(6.0, 0.0, 4.1)])   # no carrier: one by one
        tail = auto.inbox.drain(timeout=0.5) + auto.inbox.drain(timeout=0.5)
        assert sorted(m.kind for m in tail) == ["depth", "ins"]
    finally:
        if auto is not None:
            auto.close()
        plant.close()


# -- the floor -------------------------------------------------------------------------------
@pytest.mark.parametrize("transport", ["zenoh", "can"])
def test_pingpong_measures_two_empty_hops(transport, tmp_path):
    from auv.bus.pingpong import measure
    r = measure(transport, n=40, repeats=2, log_dir=tmp_path)
    assert r["n"] == 80
    assert 0 < r["min_ms"] <= r["p50_ms"] and r["min_ms"] <= r["mean_ms"]
    assert r["p50_ms"] < 200.0, r                  # loopback: far below a control period x 10
