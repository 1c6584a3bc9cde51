"""The MCAP log of a run (auv.record): read back with the ``mcap`` reader library and an
independent CDR decoder (``mcap_ros2``, what a ROS 2 tool would use), ``auv report`` on the log
of an ``auv sim`` run against that run's own metrics.json, a file cut short, a killed writer."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from auv.record.reader import read_run
from auv.record.recorder import Recorder
from auv.record.topics import SENSOR_MEASUREMENT, TOPICS, VIEW_RATE
from tests.conftest import ROOT

SCENARIO = ROOT / "configs" / "scenarios" / "ch6_fused_1hz.yaml"   # sensors, fused observer, battery
DURATION = 40.0
SET = '{"reference": {"t_ramp": 5.0}, "t_settle": 5.0}'
TICK_TOPICS = ("/estimate", "/reference", "/command", "/truth/battery")


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory) -> Path:
    """``auv sim`` as a user runs it (a real process): run.mcap beside metrics.json."""
    out = tmp_path_factory.mktemp("sim") / "out"
    proc = subprocess.run([sys.executable, "-m", "auv.cli", "sim", str(SCENARIO), "--duration",
                           str(DURATION), "--set", SET, "--out", str(out), "--no-plots"],
                          capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (out / "run.mcap").stat().st_size > 100_000
    return out


def _messages(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        msgs = [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages(log_time_order=False)]
    return summary, msgs


def test_the_file_reads_back_with_the_mcap_reader(sim_run):
    summary, msgs = _messages(sim_run / "run.mcap")
    hist = np.load(sim_run / "history.npz")
    ctl = np.load(sim_run / "control_log.npz")
    topics = {ch.topic: ch for ch in summary.channels.values()}
    # every topic of the table that a batch run writes is there, with the table's schema
    expected = {"/truth", "/truth/battery", "/estimate", "/reference", "/command", "/run/info",
                "/run/end", "/observer/counters", "/sensor/ins", "/sensor/depth", "/sensor/beacon",
                "/tf", "/viz/pose", "/viz/estimate", "/viz/reference", "/viz/scene", "/viz/fix"}
    assert expected <= set(topics), sorted(expected - set(topics))
    assert set(topics) <= set(TOPICS)
    for name, ch in topics.items():
        sch = summary.schemas[ch.schema_id]
        tp = TOPICS[name]
        assert (sch.name, ch.message_encoding) == (tp.schema, tp.encoding), name
        assert sch.encoding == {"cdr": "ros2msg", "json": "jsonschema", "protobuf": "protobuf"}[tp.encoding]
        if tp.encoding == "cdr":
            assert sch.data.decode() == tp.ros2msg()
    # counts: the summary's statistics agree with the messages; one per plant step / tick
    counts: dict[str, int] = {}
    for topic, _, _ in msgs:
        counts[topic] = counts.get(topic, 0) + 1
    stats = summary.statistics.channel_message_counts
    assert {ch.topic: stats[cid] for cid, ch in summary.channels.items()} == counts
    n_steps, n_ticks = len(hist["t"]), len(ctl["t"])
    assert n_ticks == int(DURATION * 50) and n_steps == int(DURATION / 0.005) + 1
    assert counts["/truth"] == n_steps
    for tp in TICK_TOPICS:
        assert counts[tp] == n_ticks, tp
    n_view = DURATION * VIEW_RATE
    assert n_view - 2 <= counts["/viz/pose"] <= n_view + 2
    # time order: the file is in log_time order, and log_time is the simulation time
    lt = np.array([t for _, t, _ in msgs], dtype=np.int64)
    assert np.all(np.diff(lt) >= 0)
    tick_ns = np.rint(ctl["t"] * 1e9).astype(np.int64)
    for tp in TICK_TOPICS:
        assert np.array_equal(np.array([t for n, t, _ in msgs if n == tp]), tick_ns), tp
    assert np.array_equal(np.array([t for n, t, _ in msgs if n == "/truth"]),
                          np.rint(hist["t"] * 1e9).astype(np.int64))


def test_an_independent_cdr_decoder_reads_the_values_of_the_run(sim_run):
    hist = np.load(sim_run / "history.npz")
    ctl = np.load(sim_run / "control_log.npz")
    got: dict[str, list] = {}
    with open(sim_run / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _, dec in reader.iter_decoded_messages(
                topics=["/truth", "/command", "/estimate", "/reference", "/sensor/beacon"]):
            got.setdefault(ch.topic, []).append(dec)
    for k in (0, 1, 777, len(hist["t"]) - 1):
        m = got["/truth"][k]
        assert m.t == hist["t"][k]
        for name in ("position", "quaternion", "euler", "nu", "thrust", "tau", "u", "b"):
            assert np.array_equal(np.asarray(getattr(m, name)), hist[name][k]), name
    for k in (0, 123, len(ctl["t"]) - 1):
        c, e, r = got["/command"][k], got["/estimate"][k], got["/reference"][k]
        assert c.t == e.t == r.t == ctl["t"][k]
        assert np.array_equal(c.u_cmd, ctl["u_cmd"][k]) and c.h_s == ctl["H_s"][k]
        assert np.array_equal(e.eta, ctl["est_eta"][k]) and e.fixes_accepted == ctl["fixes_accepted"][k]
        assert np.array_equal(r.eta_d, ctl["eta_d"][k]) and np.array_equal(r.ref_eta, ctl["ref_eta"][k])
    fixes = got["/sensor/beacon"]
    assert 15 <= len(fixes) <= 41                              # 1 Hz beacon for 40 s, some lost
    assert all(f.kind == "beacon" and len(f.measurement) == len(SENSOR_MEASUREMENT["beacon"])
               and f.t_arrival > f.t_meas for f in fixes)
    assert [f.seq for f in fixes] == sorted(f.seq for f in fixes)
    for f in fixes:                      # a fix measures where the vehicle was at t_meas
        j = np.searchsorted(hist["t"], f.t_meas - 1e-9)
        north, east, down, sigma = f.measurement
        err = np.linalg.norm(np.array([north, east, down]) - hist["position"][j])
        assert 0 < sigma < 5 and err < 6 * sigma + 0.5, (f.t_meas, err, sigma)


def test_auv_report_gives_the_runs_own_metrics_exactly(sim_run, tmp_path):
    out = tmp_path / "report"
    proc = subprocess.run([sys.executable, "-m", "auv.cli", "report", str(sim_run / "run.mcap"),
                           "--out", str(out), "--metrics", str(out / "metrics.json")],
                          capture_output=True, text=True, timeout=240, cwd=ROOT,
                          env={**os.environ, "COLUMNS": "120"})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    want = json.loads((sim_run / "metrics.json").read_text())
    got = json.loads((out / "metrics.json").read_text())
    assert got == want                                          # every figure, bit for bit
    assert "rms_pos_error_m" in proc.stdout and f"{want['rms_pos_error_m']:.4g}" in proc.stdout
    assert (out / "closed_loop.png").stat().st_size > 10_000
    assert (out / "estimation.png").stat().st_size > 10_000


def test_auv_sim_writes_uncompressed_chunks_unless_asked(sim_run, tmp_path):
    """The default file's chunks are uncompressed (as the processes' logs); with
    ``--mcap-compression lz4`` the same run gives lz4 chunks holding the same messages."""
    from auv.batch.cli import main as auv_sim
    out = tmp_path / "lz4"
    assert auv_sim([str(SCENARIO), "--duration", str(DURATION), "--set", SET, "--out", str(out),
                    "--no-plots", "--mcap-compression", "lz4"]) == 0
    plain, msgs = _messages(sim_run / "run.mcap")
    packed, msgs_lz4 = _messages(out / "run.mcap")
    assert {c.compression for c in plain.chunk_indexes} == {""}
    assert {c.compression for c in packed.chunk_indexes} == {"lz4"}
    assert (out / "run.mcap").stat().st_size < 0.8 * (sim_run / "run.mcap").stat().st_size
    same = [m for m in msgs if m[0] not in ("/run/info", "/run/end")]     # paths, wall times
    assert [m for m in msgs_lz4 if m[0] not in ("/run/info", "/run/end")] == same


def test_our_record_splitter_gives_what_the_mcap_library_gives(sim_run, tmp_path):
    """auv.record.reader frames the records itself (for speed) and lets the mcap library parse
    the chunks, schemas and channels: every topic's payloads, in file order, equal the
    library's, on the sim run's uncompressed file and on an lz4-compressed one."""
    from auv.record import reader as rd
    lz4 = tmp_path / "lz4.mcap"
    rec = Recorder(lz4, info={"scenario": "lz4"}, compression="lz4", chunk_size=4096)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(3000):
        z = np.full(6, 0.001 * k)
        rec.log_truth(0.005 * k, z[:3], q, z[:3], z, np.zeros(4), z, np.zeros(4), z)
    rec.close(end={"ok": True})
    for path in (sim_run / "run.mcap", lz4):
        _, msgs = _messages(path)
        lib: dict[str, list[bytes]] = {}
        for topic, _, payload in msgs:
            lib.setdefault(topic, []).append(payload)
        ours: dict[str, list[bytes]] = {}
        got = rd.RunData()
        rd._read_records(path, got, ours)
        assert got.complete and not got.cut
        assert {k: len(v) for k, v in ours.items()} == {k: len(v) for k, v in lib.items()}
        assert ours == lib, path.name
    assert len(ours["/truth"]) == 3000


def test_a_file_cut_short_is_read_up_to_the_cut(sim_run, tmp_path):
    data = (sim_run / "run.mcap").read_bytes()
    full = read_run(sim_run / "run.mcap")
    assert full.complete and not full.cut
    t_full = full.columns("/truth")["t"]
    read = []
    for frac in (0.3, 0.6, 0.95):
        p = tmp_path / f"cut{frac}.mcap"
        p.write_bytes(data[: int(len(data) * frac)])           # as a kill leaves it: no footer
        run = read_run(p)
        assert not run.complete
        t = run.columns("/truth")["t"]
        assert 0 < len(t) < len(t_full)
        assert np.array_equal(t, t_full[: len(t)])              # a prefix of the run, unchanged
        assert len(t) >= (frac - 0.25) * len(t_full)            # lost at most about a chunk
        assert run.end is None and run.info["scenario"] == "ch6_fused_1hz"
        from auv.batch.report import metrics_of
        m = metrics_of(run)                                     # the metrics of the part that ran
        assert m["sim_time_s"] == pytest.approx(t[-1] - t[0])
        read.append(len(t))
    assert read == sorted(read)


CHILD = """
import sys, time, numpy as np
from auv.record.recorder import Recorder
rec = Recorder(sys.argv[1], info={"scenario": "killed"}, buffer_rows=int(sys.argv[2]))
z3, z6, q = np.zeros(3), np.zeros(6), np.array([1.0, 0, 0, 0])
t0 = time.monotonic()
print("ready", flush=True)
while True:                                   # simulation time = wall time since the start
    rec.log_truth(time.monotonic() - t0, z3, q, z3, z6, np.zeros(4), z6, np.zeros(4), z6)
    time.sleep(0.002)
"""


@pytest.mark.parametrize("buffer_rows", [0, 64])
def test_a_killed_writer_loses_at_most_its_last_second(tmp_path, buffer_rows):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path), str(buffer_rows)],
                            stdout=subprocess.PIPE,
                            text=True, cwd=ROOT)
    try:
        assert proc.stdout.readline().strip() == "ready"
        t_ready = time.monotonic()
        time.sleep(3.0)
        t_kill = time.monotonic() - t_ready
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    run = read_run(path)
    assert not run.complete and run.info["scenario"] == "killed"
    t = run.columns("/truth")["t"]
    # one chunk holds ~4000 of these messages (15 s): without the flusher nothing would be there
    assert t[-1] >= t_kill - 1.0 - 0.5, (t[-1], t_kill)         # 1 s flush period, 0.5 s slack


def test_buffered_rows_are_the_same_messages(tmp_path):
    """Recorder(buffer_rows=...) packs a block of rows at once: the same bytes, the same
    drops (a bad row in a block is dropped alone)."""
    rng = np.random.default_rng(2)
    rows = [(0.005 * k, *(rng.normal(size=n) for n in (3, 4, 3, 6, 4, 6, 4, 6))) for k in range(300)]
    rows[77] = (rows[77][0], np.zeros(2), *rows[77][2:])             # a bad row
    payloads = {}
    for n in (0, 32):
        rec = Recorder(tmp_path / f"b{n}.mcap", view_rate=0, buffer_rows=n)
        for r in rows:
            rec.log_truth(*r)
            rec.log_estimate(r[0], r[4], r[4], 3, 1)
        rec.close()
        assert rec.dropped == {"/truth": 1} and rec.counts["/truth"] == 299
        with open(tmp_path / f"b{n}.mcap", "rb") as f:
            payloads[n] = sorted((ch.topic, m.log_time, m.data)
                                 for _, ch, m in make_reader(f).iter_messages())
    assert payloads[0] == payloads[32]


def test_truth_rows_of_a_tick_are_the_per_step_messages_in_order(tmp_path):
    """``log_truth_rows`` (the plant process logs its steps of a tick as one block) writes the
    bytes, log times and order of ``log_truth`` per step, viewer topics included (the scene's
    thrust arrows and the map fix come from the block's rows); a block with a bad column goes
    row by row and is dropped as log_truth drops it."""
    from auv.record.info import DEFAULT_ORIGIN
    from auv.record.recorder import VehicleGeometry
    from auv.vehicle.model import load_vehicle
    rng = np.random.default_rng(7)
    geo = VehicleGeometry.of(load_vehicle(ROOT / "configs" / "vehicles" / "mares.yaml"))
    blocks = []
    for k in range(60):                                   # ticks of 1..5 steps of 5 ms
        m = int(rng.integers(1, 6))
        t0 = 0.005 * sum(len(b[0]) for b in blocks)
        cols = [rng.normal(size=(m, n)) for n in (3, 4, 3, 6, 4, 6)]
        cols[0][:, 2] = rng.uniform(-1, 20, m)            # depth, some above the surface
        blocks.append((t0 + 0.005 * np.arange(1, m + 1), *cols, rng.normal(size=4),
                       rng.normal(size=(m, 6))))
    blocks[11] = (blocks[11][0], np.zeros((len(blocks[11][0]), 2)), *blocks[11][2:])   # bad position
    blocks[12] = (*blocks[12][:5], np.zeros((len(blocks[12][0]), 2)), *blocks[12][6:])  # 2 thrusters
    got = {}
    for mode in ("rows", "block"):
        rec = Recorder(tmp_path / f"{mode}.mcap", vehicle=geo, origin=DEFAULT_ORIGIN)
        for t, pos, q, eu, nu, thr, tau, u, b in blocks:
            if mode == "block":
                rec.log_truth_rows(t, pos, q, eu, nu, thr, tau, u, b)
            else:
                for j in range(len(t)):
                    rec.log_truth(float(t[j]), pos[j], q[j], eu[j], nu[j], thr[j], tau[j], u, b[j])
        rec.close()
        got[mode] = [(topic, lt, data) for topic, lt, data in _messages(tmp_path / f"{mode}.mcap")[1]
                     if topic != "/run/end"]
        got[mode + " counts"] = (rec.counts, rec.dropped)
    assert got["rows"] == got["block"]
    assert got["rows counts"] == got["block counts"]
    n_bad = len(blocks[11][0])
    assert got["block counts"][1] == {"/truth": n_bad}
    assert {"/tf", "/viz/pose", "/viz/scene", "/viz/fix"} <= {m[0] for m in got["block"]}


def test_bad_input_is_counted_and_dropped_not_raised(tmp_path):
    rec = Recorder(tmp_path / "bad.mcap", view_rate=0)
    z6 = np.zeros(6)
    rec.log_estimate(0.0, np.zeros(5), z6)                     # wrong size
    rec.log_estimate(0.0, "garbage", z6)                       # not numbers
    rec.log_truth(0.0, np.zeros(2), np.zeros(4), np.zeros(3), z6, (), z6, (), z6)
    rec.log_sample(object())                                   # no kind
    rec.log_json("/events/mode", 0.0, {"mode": object()})      # not JSON
    rec.log_estimate(0.02, z6, np.full(6, np.nan))             # NaN is a value: written
    rec.close()
    assert rec.dropped == {"/estimate": 2, "/truth": 1, "/sensor/?": 1, "/events/mode": 1}
    run = read_run(tmp_path / "bad.mcap")
    assert run.counts.get("/estimate") == 1 and np.isnan(run.columns("/estimate")["nu"]).all()


@pytest.mark.parametrize("deferred", [False, True])
def test_the_autopilot_sink_writes_the_rows_of_the_log(tmp_path, deferred):
    """The LogSink the autopilot process hands its Autopilot: its row becomes the tick topics.
    Deferred (the process): a row is held until ``write()``, after the command is out."""
    from autopilot.core import MemoryLog, row_keys
    rec = Recorder(tmp_path / "sink.mcap", view_rate=0)
    sink, mem = rec.autopilot_sink(deferred=deferred), MemoryLog()
    keys = row_keys(observer=True, theta=False, pacing=True)
    rng = np.random.default_rng(3)
    written = 0
    for k in range(50):
        vals = (rng.normal(size=6), rng.normal(size=6), k // 10, k // 25, 0.02 * k,
                rng.normal(size=6), rng.normal(size=6), rng.normal(size=6), rng.normal(size=4),
                rng.normal(size=6), float(rng.random()), float(rng.random()))
        sink.append_row(keys, vals)
        mem.append_row(keys, vals)
        if deferred:
            assert rec.counts.get("/command", 0) == written   # held, not yet written
            if k % 7 != 3:                                    # sometimes two ticks at once
                sink.write()
                written = k + 1
                assert rec.counts["/command"] == written
    sink.write()
    rec.close()
    log, want = read_run(tmp_path / "sink.mcap").autopilot_log(), mem.arrays()
    assert set(log) == set(want)
    for k in want:
        assert np.array_equal(log[k], want[k]), k


def test_the_map_fix_is_the_geodesy_of_the_position():
    """/viz/fix linearises auv.vehicle.geo about a reference it moves with the vehicle."""
    from auv.record.view import Geodetic
    from auv.vehicle.geo import ned_to_geodetic
    from auv.vehicle.mission import Origin
    o = Origin(41.178, -8.598, 0.0)
    geo = Geodetic(o)
    track = np.cumsum(np.random.default_rng(5).normal(0.0, 1.0, (3000, 3)) + [0.5, 0.3, 0.0], axis=0)
    got = np.array([geo(p) for p in track])
    lat, lon, alt = ned_to_geodetic(track[:, 0], track[:, 1], track[:, 2], o)
    m_per_deg = 111_000.0
    assert np.abs(got[:, 0] - lat).max() * m_per_deg < 2e-3
    assert np.abs(got[:, 1] - lon).max() * m_per_deg * np.cos(np.radians(o.lat)) < 2e-3
    assert np.allclose(got[:, 2], alt)
