"""The live Foxglove view (``auv hil --foxglove PORT``), seen by a real WebSocket client.

The client speaks the ``foxglove.websocket.v1`` protocol with ``websockets`` (no Foxglove code
on this side; foxglove-sdk 0.30's server accepts it under its new name ``foxglove.sdk.v1``,
the same messages, so the client offers both names): it reads the server's ``serverInfo`` and ``advertise``, subscribes to the
estimate and truth poses, the errors and the log, and decodes the binary message frames
(opcode 1: subscription id, log time, payload). The poses are protobuf: they are decoded with
the FileDescriptorSet the server advertises (``google.protobuf``), not with a schema of ours.

Also: a host that is not loopback is refused with one line and nothing is bound, by the
launcher and by the autopilot process itself; the fitted map to latitude / longitude is
within 1 mm of the exact one 2 km out; the shipped layout names only topics the view serves.
Processes are stopped by PID (their process group) whatever happens; every wait is bounded.
"""
from __future__ import annotations

import asyncio
import base64
import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import foxglove.layouts as fl
import numpy as np
import pytest
import websockets

from auv.record.live import LIVE_TOPICS, GeoMap, LiveView, LiveViewError
from auv.record.recorder import VehicleGeometry
from auv.vehicle.geo import ned_to_geodetic
from auv.vehicle.mission import Origin

ROOT = Path(__file__).resolve().parents[1]
SC = ROOT / "configs" / "scenarios" / "ch6_fused_1hz.yaml"
LAYOUT = ROOT / "configs" / "foxglove" / "auv.json"
# the protocol of foxglove.websocket.v1; foxglove-sdk's server names it foxglove.sdk.v1 (the
# same messages, renamed) and refuses the old name alone: the client offers both
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
RUN_S = 60.0                      # s simulated: ~12 s of lockstep on the loaded 2-core machine


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_is_free(port: int, host: str = "127.0.0.1") -> bool:
    """Nobody listens on it (SO_REUSEADDR: a closed connection's TIME_WAIT does not count)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
        return True


def stop(p: subprocess.Popen) -> None:
    """SIGTERM the process group by PID, SIGKILL after 10 s."""
    if p.poll() is None:
        try:
            os.killpg(p.pid, signal.SIGTERM)
            p.wait(timeout=10)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=10)


def decoder(channel: dict):
    """A protobuf message class from the channel's advertised FileDescriptorSet."""
    assert channel["encoding"] == "protobuf" and channel["schemaEncoding"] == "protobuf", channel
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # (not at collection)
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    todo = list(fds.file)
    while todo:                                     # dependencies first, whatever their order
        left = []
        for f in todo:
            try:
                pool.Add(f)
            except TypeError:
                left.append(f)
        assert len(left) < len(todo), [f.name for f in left]
        todo = left
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


async def watch(port: int, want: dict[str, int], deadline: float,
                until_closed: bool = False) -> tuple[dict, dict, dict]:
    """Connect (retrying until the server is up), read the advertised channels, subscribe
    to all of them (as Foxglove with the shipped layout does) and collect (log time ns,
    payload) per topic until ``want`` (topic -> count) is met, or ``until_closed``, until the
    server goes (the run's end) or the deadline."""
    ws = None
    while ws is None:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS,
                                          open_timeout=5, max_size=None)
        except (OSError, asyncio.TimeoutError, websockets.exceptions.InvalidHandshake):
            if time.monotonic() > deadline:
                raise TimeoutError(f"no Foxglove server on 127.0.0.1:{port}")
            await asyncio.sleep(0.2)
    info, channels, got = {}, {}, {t: [] for t in want}
    try:
        assert ws.subprotocol in SUBPROTOCOLS, ws.subprotocol
        subs: dict[int, str] = {}
        while time.monotonic() < deadline:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.1, deadline - time.monotonic()))
            except (asyncio.TimeoutError, websockets.exceptions.ConnectionClosed):
                break
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg["op"] == "serverInfo":
                    info = msg
                elif msg["op"] == "advertise":
                    new = []
                    for c in msg["channels"]:
                        channels[c["topic"]] = c
                        sid = len(subs) + 1
                        subs[sid] = c["topic"]
                        new.append({"id": sid, "channelId": c["id"]})
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if raw[0] != 0x01:                      # 0x02: the server's time
                continue
            sid, log_time = struct.unpack_from("<IQ", raw, 1)
            got.setdefault(subs[sid], []).append((log_time, bytes(raw[13:])))
            if until_closed:
                continue                            # to the end of the run: what it cost
            if all(len(got[t]) >= n for t, n in want.items()):
                break
    finally:
        await ws.close()
    return info, channels, got


def test_a_websocket_client_sees_the_vehicle_move_in_simulation_time(tmp_path):
    port = free_port()
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "auv.cli", "hil", str(SC), "--duration", str(RUN_S),
           "--set", json.dumps({"reference": {"t_ramp": 5.0}}), "--out", str(out),
           "--no-plots", "--foxglove", str(port)]
    log = open(tmp_path / "hil.log", "w")
    p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                         start_new_session=True, cwd=ROOT)
    try:
        want = {"/viz/estimate": 60, "/viz/pose": 60, "/viz/errors": 60}
        info, channels, got = asyncio.run(watch(port, want, time.monotonic() + 180,
                                                until_closed=True))
        rc = p.wait(timeout=300)
    finally:
        stop(p)
        log.close()
    text = (tmp_path / "hil.log").read_text()
    assert rc == 0, text[-3000:]
    # the server and its channels
    assert "time" in info.get("capabilities", []), info
    missing = {t.topic for t in LIVE_TOPICS} - set(channels)
    assert not missing, f"not advertised: {missing}; advertised {sorted(channels)}"
    assert channels["/viz/errors"]["encoding"] == "json"
    # the estimate: protobuf foxglove.PoseInFrame, decoded with the advertised schema
    assert channels["/viz/estimate"]["schemaName"] == "foxglove.PoseInFrame"
    Pose = decoder(channels["/viz/estimate"])
    est = [(lt, Pose.FromString(b)) for lt, b in got["/viz/estimate"]]
    truth = [(lt, decoder(channels["/viz/pose"]).FromString(b)) for lt, b in got["/viz/pose"]]
    assert len(est) >= 60 and len(truth) >= 60, (len(est), len(truth), text[-2000:])
    t_est = np.array([lt for lt, _ in est]) / 1e9
    P = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in est])
    stamp = np.array([m.timestamp.seconds + 1e-9 * m.timestamp.nanos for _, m in est])
    assert np.allclose(stamp, t_est, atol=1e-6)                    # stamp = log time
    assert np.all(np.diff(t_est) > 0), "log times must increase"
    # simulation time, decimated to 10 Hz: 0.1 s apart, within the run (not wall time)
    assert np.allclose(np.diff(t_est), 0.1, atol=1e-6), np.diff(t_est)[:10]
    assert t_est[-1] <= RUN_S + 1e-6
    assert [m.frame_id for _, m in est[:1]] == ["ned"]
    step = np.linalg.norm(np.diff(P, axis=0), axis=1)
    assert step.sum() > 2.0, f"the vehicle did not move: {step.sum():.3f} m in {len(P)} poses"
    assert np.all(step < 1.0), step.max()                           # < 10 m/s between poses
    q = np.array([[m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y,
                   m.pose.orientation.z] for _, m in est])
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    # the truth from the plant (the bus's truth topic), and the estimate close to it
    t_tr = np.array([lt for lt, _ in truth]) / 1e9
    Pt = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in truth])
    common = np.intersect1d(np.round(t_est, 6), np.round(t_tr, 6))
    assert len(common) >= 30, (t_est[:5], t_tr[:5])
    i = np.searchsorted(np.round(t_est, 6), common)
    j = np.searchsorted(np.round(t_tr, 6), common)
    err = np.linalg.norm(P[i] - Pt[j], axis=1)
    assert np.median(err) < 3.0, err
    rows = [json.loads(b) for _, b in got["/viz/errors"]]
    ests = [r["estimate_error_m"] for r in rows if "estimate_error_m" in r]
    assert ests and all(math.isfinite(e) for e in ests)
    assert any("tracking_error_m" in r for r in rows)
    # what it cost the loop, from the autopilot's own statistics
    st = json.loads((out / "autopilot_stats.json").read_text())
    live = st["live"]
    assert live["errors"] == 0 and live["truth_seen"] and live["published"] >= 500, live
    print(f"\nlive view: {live['published']} publishes, {live['mean_us_per_tick']:.1f} us per "
          f"control tick on average, {live['cpu_us_per_tick']:.1f} us of CPU (max "
          f"{live['max_us']:.0f} us), loop compute p50 "
          f"{st['loop']['compute_p50_ms']:.3f} ms; received: "
          + ", ".join(f"{k} {len(v)}" for k, v in sorted(got.items())))
    # generous bounds, for a loaded 2-core machine: measured ~30-60 us wall on a quiet one and
    # 345 us wall (137 us of CPU) on CI, where the websocket thread and the other worker compete
    assert live["cpu_us_per_tick"] < 1000.0, live
    assert live["mean_us_per_tick"] < 3000.0, live
    assert port_is_free(port), "the server's port is still bound after the run"


def test_a_host_off_this_machine_is_refused_and_nothing_is_bound(tmp_path):
    port = free_port()
    for cmd in ([sys.executable, "-m", "auv.cli", "hil", str(SC), "--out", str(tmp_path / "hil"),
                 "--foxglove", str(port), "--foxglove-host", "0.0.0.0"],
                [sys.executable, "-m", "autopilot", str(SC), "--out", str(tmp_path / "ap"),
                 "--foxglove", str(port), "--foxglove-host", "192.168.1.20"]):
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             stdin=subprocess.DEVNULL, start_new_session=True, cwd=ROOT)
        try:
            text, _ = p.communicate(timeout=120)
        finally:
            stop(p)
        lines = [ln for ln in text.strip().splitlines() if ln.strip()]
        assert p.returncode == 2, text
        assert len(lines) == 1 and "not a loopback address" in lines[0], text
        assert port_is_free(port, "0.0.0.0"), "something was bound"
    assert not (tmp_path / "hil").exists()                  # refused before anything started
    geo = VehicleGeometry(1.5, 0.2, np.zeros((1, 3)), np.array([[1.0, 0, 0]]), 10.0)
    with pytest.raises(LiveViewError, match="not a loopback"):
        LiveView(port, Origin(41.178, -8.598), 0.02, geo, host="10.1.2.3")
    assert port_is_free(port, "0.0.0.0")


def test_a_taken_port_is_one_clear_error():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        geo = VehicleGeometry(1.5, 0.2, np.zeros((1, 3)), np.array([[1.0, 0, 0]]), 10.0)
        with pytest.raises(LiveViewError, match=f"cannot serve on 127.0.0.1:{port}"):
            LiveView(port, Origin(41.178, -8.598), 0.02, geo)


def test_the_fitted_map_is_within_a_millimetre_of_pymap3d_2_km_out():
    o = Origin(41.178, -8.598, 0.0)
    geo = GeoMap(o)
    rng = np.random.default_rng(17)
    worst = 0.0
    for n, e in rng.uniform(-2000.0, 2000.0, size=(20, 2)):
        lat, lon, _ = ned_to_geodetic(n, e, 0.0, o)
        la, lo = geo(n, e)
        dn = (la - float(lat)) * math.radians(1) * 6.371e6
        de = (lo - float(lon)) * math.radians(1) * 6.371e6 * math.cos(math.radians(o.lat))
        worst = max(worst, math.hypot(dn, de))
    assert worst < 1e-3, worst
    t0 = time.perf_counter()
    for _ in range(1000):
        geo(1234.5, -987.6)
    assert (time.perf_counter() - t0) / 1000 < 50e-6       # ~1 us; the exact map ~2 ms


def test_the_shipped_layout_opens_the_topics_the_view_serves():
    layout = json.loads(LAYOUT.read_text())
    served = {t.topic for t in LIVE_TOPICS}
    cfg = layout["configById"]
    kinds = {k.split("!")[0] for k in cfg}
    assert {"3D", "Map", "Plot", "Log"} <= kinds, kinds

    def panels(node):
        if isinstance(node, str):
            yield node
        else:
            yield from panels(node["first"])
            yield from panels(node["second"])
    assert set(panels(layout["layout"])) == set(cfg)         # every panel is placed, once
    named: set[str] = set()
    for key, c in cfg.items():
        kind = key.split("!")[0]
        if kind == "3D":
            named |= set(c["topics"])
        elif kind == "Map":
            named |= {t for t in served if t.startswith("/viz/fix") or t == "/viz/mission"} \
                - set(c.get("disabledTopics", []))
            named.add(c["followTopic"])
        elif kind == "Plot":
            named |= {p["value"].split(".")[0] for p in c["paths"]}
        elif kind == "Log":
            named.add(c["topicToRender"])
    assert named <= served, named - served
    assert {"/viz/scene", "/viz/estimate", "/viz/pose", "/viz/errors", "/log"} <= named


def test_the_autopilot_inbox_takes_the_plants_truth_states_and_drops_repeats():
    """Truth is unnumbered on the wire (seq 0): the inbox takes each newer state (it took
    only the first before) and still drops a repeat or an older one."""
    from auv.bus.inbox import Inbox
    from auv.bus.wire import Codec
    from auv.vehicle.messages import PlantState
    codec, box = Codec(n_thr=4), Inbox(Codec(n_thr=4))

    def state(t):
        return PlantState(t, np.array([t, 0.0, 5.0]), np.array([1.0, 0, 0, 0]), np.zeros(3),
                          np.zeros(6), np.zeros(4), np.zeros(6), np.zeros(6))
    for k, t in enumerate((0.1, 0.2, 0.2, 0.15, 0.3)):
        box.put("truth", codec.encode(state(t), 0))
    got = [m.t for m in box.drain()]
    assert got == [0.1, 0.2, 0.3]
    c = box.counters()["truth"]
    assert c["ok"] == 3 and c["stale"] == 2, c


def test_modes_arming_and_failsafes_reach_the_log_panel_topic():
    """The MAVLink side's own VehicleCommands changing, a real client on /log."""
    from autopilot.process.mavlink.interface import MODES, VehicleCommands
    geo = VehicleGeometry(1.5, 0.2, np.zeros((1, 3)), np.array([[1.0, 0, 0]]), 10.0)
    view = LiveView(free_port(), Origin(41.178, -8.598), 0.02, geo)
    cmds = VehicleCommands()
    eta = np.zeros(6)

    async def run():
        async with websockets.connect(f"ws://127.0.0.1:{view.port}", subprotocols=SUBPROTOCOLS) as ws:
            chans = {}
            while "/log" not in chans:
                m = json.loads(await asyncio.wait_for(ws.recv(), 10))
                if m["op"] == "advertise":
                    chans.update({c["topic"]: c for c in m["channels"]})
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 1, "channelId": chans["/log"]["id"]}]}))
            await asyncio.sleep(0.3)
            steps = [dict(armed=True), dict(mode=MODES["AUTO"]),
                     dict(failsafes={"beacon": 0}), dict(failsafes={}),
                     dict(mode=MODES["SURFACE"], armed=False)]
            for k, change in enumerate(steps):
                for key, v in change.items():
                    setattr(cmds, key, v)
                view.tick(0.1 * k, eta, None, np.zeros(1), False, cmds)
            view.tick(1.0, eta, None, np.zeros(1), True, cmds)      # the loop's safe state
            Log = decoder(chans["/log"])
            lines = []
            while len(lines) < 8:
                raw = await asyncio.wait_for(ws.recv(), 10)
                if isinstance(raw, bytes) and raw[0] == 1:
                    lines.append(Log.FromString(raw[13:]))
            return lines
    try:
        lines = asyncio.run(run())
    finally:
        view.close()
    text = [m.message for m in lines]
    assert text == ["mode MANUAL", "armed", "mode AUTO", "failsafe beacon: action 0",
                    "failsafe beacon cleared", "mode SURFACE", "disarmed",
                    "SAFE: sensor loss, zero thrust"], text
    t = [m.timestamp.seconds + 1e-9 * m.timestamp.nanos for m in lines]
    assert t == sorted(t) and t[-1] == pytest.approx(1.0)         # simulation time
    assert view.n_errors == 0


def test_the_layouts_panel_settings_are_keys_foxglove_knows():
    """Each panel's settings use only keys of Foxglove's own layout schema, as foxglove-sdk's
    ``foxglove.layouts`` (generated from it) spells them; ``title`` in a config is the
    exported-layout form of the panel title."""
    def keys(cls, **kw):
        return set(cls(**kw)._to_dict())
    known = {"3D": keys(fl.ThreeDeeConfig), "Map": keys(fl.MapConfig) | {"center"},
             "Plot": keys(fl.PlotConfig) | {"title"}, "Log": keys(fl.LogConfig)}
    series = keys(fl.PlotSeries, value="/x")
    pose = keys(fl.BaseRendererPoseTopicSettings)
    scene = keys(fl.BaseRendererSceneUpdateTopicSettings)
    grid = keys(fl.BaseRendererGridLayerSettings)
    camera = keys(fl.ThreeDeeCameraState)
    cfg = json.loads(LAYOUT.read_text())["configById"]
    for key, c in cfg.items():
        kind = key.split("!")[0]
        assert set(c) <= known[kind], (key, set(c) - known[kind])
        if kind == "Plot":
            for s in c["paths"]:
                assert set(s) <= series, set(s) - series
        if kind == "3D":
            assert set(c["cameraState"]) <= camera
            for topic, t in c["topics"].items():
                allowed = scene if topic in ("/viz/scene", "/viz/tracks") else pose
                assert set(t) <= allowed, (topic, set(t) - allowed)
            for layer in c["layers"].values():
                assert set(layer) <= grid, set(layer) - grid
