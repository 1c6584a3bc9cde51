"""The process stack for real: plant and autopilot as OS processes over zenoh (loopback TCP)
or CAN frames (python-can-remote on loopback), lockstep and realtime clocks, faults.

Every process a test starts is stopped by PID in a ``finally`` (the launcher does it for the
runs it owns). Timing bounds are generous: this 2-core machine stalls 10-25 ms now and then.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from auv.batch.closed_loop import run_closed_loop
from auv.bus.inbox import spin_default
from auv.scenario import load_scenario
from auv.hil.launcher import free_port, launch
from auv.hil.log import read_log
from auv.hil.mcap_log import process_logs
from tests.conftest import ROOT

SC = ROOT / "configs" / "scenarios" / "ch6_fused_1hz.yaml"
SHORT = {"duration": 30.0, "reference": {"t_ramp": 5.0}}


def batch(over: dict):
    sc = load_scenario(SC, over)
    return sc, run_closed_loop(sc)


def logs(out: Path) -> tuple[dict, dict, dict, dict]:
    """(plant rows, autopilot log) from the processes' MCAP logs, and their statistics."""
    return (*process_logs(out),
            json.loads((out / "plant_stats.json").read_text()),
            json.loads((out / "autopilot_stats.json").read_text()))


def plant_states(res) -> np.ndarray:
    s = res.sim
    return np.hstack([s.position, s.quaternion, s.nu, s.thrust])


def run_stack(tmp: Path, transport: str = "zenoh", clock: str = "lockstep", over: dict | None = None,
              timeout: float = 240.0, **kw) -> dict:
    rcs = launch(SC, tmp, transport, clock, over or SHORT, timeout=timeout, echo=lambda *_: None, **kw)
    assert rcs["plant"] == 0 and rcs["autopilot"] == 0, (rcs, (tmp / "plant.log").read_text()[-2000:],
                                                          (tmp / "autopilot.log").read_text()[-2000:])
    return rcs


def no_stack_processes(pids: list[int]) -> bool:
    return not any(psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE
                   for p in pids)


# 1. Lockstep: the same computation as the in-process run --------------------------------
def test_lockstep_with_the_bounded_law_is_bit_identical_to_the_batch_run(tmp_path):
    """The bounded form keeps state in guidance (path clock, LOS angle filter): the process
    runs it as batch does, to the bit; here with the waits polling 200 µs before they sleep
    (``--spin-us``; the other lockstep tests run the default, 0 on this 2-core machine)."""
    over = {**SHORT, "controller": {"form": "bounded"}}
    spin = ["--spin-us", "200"]
    run_stack(tmp_path, over=over, extra_plant=spin, extra_autopilot=spin)
    _, al, ps, ast = logs(tmp_path)
    _, res = batch(over)
    assert np.array_equal(al["u_cmd"], res.log["u_cmd"])
    assert np.array_equal(al["path_slip"], res.log["path_slip"])
    assert np.array_equal(al["eta_d"], res.log["eta_d"])            # the filtered LOS angles
    for st in (ps, ast):                                            # the waits polled
        assert st["lockstep_spin_us"] == 200.0 and st["spins"] + st["spin_misses"] > 100, st
    assert 0 < ast["loop_cpu_s"] <= 1.05 * ast["loop_wall_s"] * len(os.sched_getaffinity(0))


def test_lockstep_over_zenoh_is_bit_identical_to_the_batch_run(tmp_path):
    run_stack(tmp_path)
    pl, al, ps, ast = logs(tmp_path)
    assert ps["lockstep_spin_us"] == spin_default(len(os.sched_getaffinity(0)))   # the default
    _, res = batch(SHORT)
    assert pl["x"].shape == plant_states(res).shape
    assert np.array_equal(pl["x"], plant_states(res))              # every plant step, every state
    assert np.array_equal(al["u_cmd"], res.log["u_cmd"])            # every command
    assert np.array_equal(al["est_eta"], res.log["est_eta"])        # every estimate
    assert ast["loop"]["ticks"] == len(res.log["t"])
    assert ast["lockstep_missing"] == 0          # (a stall > 0.25 s may repeat a tick: harmless)


def test_a_paced_lockstep_run_keeps_to_its_speedup_and_is_bit_identical_to_the_batch_run(tmp_path):
    """``--speedup 10``: the 30 s run takes at least 3 s of wall time (the plant sends no tick
    sooner than a control period / 10 after the one before) and is the batch run bit for bit."""
    run_stack(tmp_path, extra_plant=["--speedup", "10"])
    pl, al, ps, ast = logs(tmp_path)
    _, res = batch(SHORT)
    assert np.array_equal(pl["x"], plant_states(res))
    assert np.array_equal(al["u_cmd"], res.log["u_cmd"])
    assert ps["speedup"] == 10.0 and ps["paced_s"] > 0
    assert 5.0 < ps["real_time_factor"] <= 10.0 * 1.01, ps["real_time_factor"]


@pytest.mark.parametrize("args", [["--speedup", "0"], ["--speedup", "nan"],
                                  ["--speedup", "2", "--clock", "realtime"],
                                  ["--spin-us", "-1"], ["--spin-us", "6000"], ["--spin-us", "nan"]])
def test_a_speedup_or_a_spin_that_cannot_be_used_is_refused_before_anything_starts(args, capsys):
    from auv.hil.launcher import main as hil_main
    from auv.hil.run import main as run_main
    flag = args[0]
    assert hil_main([str(SC), *args]) == 2
    assert flag in capsys.readouterr().out
    assert run_main([str(ROOT / "configs" / "missions" / "harbour_box.yaml"), *args]) == 2
    assert flag in capsys.readouterr().out
    plant = subprocess.run([sys.executable, "-m", "plant_sim", str(SC), *args], capture_output=True,
                           text=True, timeout=60)
    assert plant.returncode == 2 and flag in plant.stderr


def test_a_speedup_so_slow_that_the_ticks_would_look_like_sensor_loss_is_refused():
    """0.05x at 50 Hz: a tick every 0.4 s of wall time, more than the plant allows (0.25 s),
    since the autopilot takes 1 s without samples for a sensor loss."""
    plant = subprocess.run([sys.executable, "-m", "plant_sim", str(SC), "--speedup", "0.05"],
                           capture_output=True, text=True, timeout=60)
    assert plant.returncode == 2 and "a tick every 0.4 s" in plant.stderr, plant.stderr


@pytest.fixture(scope="module")
def can_short(tmp_path_factory) -> Path:
    """The SHORT run over CAN in lockstep, once for the module: the 200/50 Hz case below and
    the clean run the random-frames test compares with."""
    out = tmp_path_factory.mktemp("can_short")
    run_stack(out, transport="can")
    return out


@pytest.mark.parametrize("rates", [{}, {"plant": {"dt": 1 / 300}, "controller": {"rate": 60.0}}],
                         ids=["200/50Hz", "300/60Hz"])
def test_lockstep_over_can_differs_only_by_the_dbc_quantisation(tmp_path, rates, can_short):
    from auv.scenario import merge
    over = merge(SHORT, rates)        # 60 Hz ticks are not multiples of the 1e-4 s CAN time step
    if rates:
        run_stack(tmp_path, transport="can", over=over)
        out = tmp_path
    else:
        out = can_short
    pl, al, _, ast = logs(out)
    _, res = batch(over)
    X = plant_states(res)
    assert pl["x"].shape == X.shape and ast["lockstep_missing"] == 0
    assert not np.array_equal(pl["x"], X)                           # CAN really quantises
    dp = np.abs(pl["x"][:, :3] - X[:, :3]).max()
    du = np.abs(al["u_cmd"] - res.log["u_cmd"]).max()
    # INS angles at 2.5e-5 rad, velocities at 2.5e-4 m/s, times at 1e-4 s (auv/bus/can_layout.py):
    # over 30 s the trajectories stay within centimetres
    assert 0 < dp < 0.05, dp
    assert du < 5.0, du                                             # N, of commands up to ~700 N


# 2. Realtime: rates and sensor timing -----------------------------------------------------
# Generous bounds that hold while other processes load both cores (tests/test_load.py runs
# one such case on purpose); the exact figures are benchmarks/bench_hil.py's.
MAX_STALL_S = 0.4                 # below the plant's 0.5 s command timeout


def check_realtime_loop(loop: dict, rate: float, duration: float) -> None:
    """The loop kept its rate: mean achieved rate within 10 %, every deadline of the run a
    tick or a counted skip (the scheduler skips missed deadlines after a stall, auv/hil/clock.py),
    and no stall as long as the plant's command timeout."""
    assert loop["rate_hz"] == pytest.approx(rate, rel=0.10), loop
    deadlines = loop["ticks"] + loop["skipped_deadlines"]
    assert abs(deadlines - rate * duration) <= 0.02 * rate * duration + 3, loop
    assert loop["ticks"] >= 0.90 * rate * duration, loop
    assert loop["lateness_max_ms"] < 1e3 * MAX_STALL_S, loop


# 50 Hz, the default rate; 200 Hz is kept, under load on both cores, by tests/test_load.py
# (the same check_realtime_loop), so a second idle run here showed nothing more
@pytest.mark.realtime                  # rates measured: run alone, not beside the other workers
@pytest.mark.parametrize("rate", [50.0])
def test_realtime_loop_and_sensor_rates_as_configured(tmp_path, rate):
    over = {"duration": 6.0, "reference": {"t_ramp": 2.0}, "controller": {"rate": rate},
            "sensor_overrides": {"ins": {"dropout": 0.1}, "beacon": {"rate": 2.0, "dropout": 0.3}}}
    run_stack(tmp_path, clock="realtime", over=over, timeout=60.0)
    _, al, ps, ast = logs(tmp_path)
    check_realtime_loop(ast["loop"], rate, 6.0)
    T = ps["sim_time_s"]
    sens = ps["sensors"]
    for kind, hz in (("ins", 50.0), ("depth", 10.0), ("beacon", 2.0)):
        s = sens[kind]
        assert abs(s["measured"] - hz * T) <= 1, (kind, s)
        assert s["published"] == s["measured"] - s["dropped"] or kind == "beacon"   # late fixes
        got = ast["rx"].get(kind, {}).get("ok", 0)
        assert got == s["published"], (kind, got, s)                  # loopback loses nothing
    ins = sens["ins"]
    p, n = 0.1, ins["measured"]
    assert abs(ins["dropped"] / n - p) < 4 * np.sqrt(p * (1 - p) / n)
    assert ps["cmd_timeouts"] == 0 and ast["safe_events"] == 0
    # the loop's threads at SCHED_FIFO 20 by default, where a process may (CAP_SYS_NICE)
    fifo_ok = subprocess.run([sys.executable, "-c", "import os; os.sched_setscheduler(0, "
                              "os.SCHED_FIFO, os.sched_param(20))"], capture_output=True,
                             timeout=30).returncode == 0
    assert ast["scheduling"] == "SCHED_FIFO 20" if fifo_ok else ast["scheduling"].startswith("normal (SCHED_FIFO 20")


# 3. Faults --------------------------------------------------------------------------------
class Stack:
    """Plant and autopilot started by hand (so a test can kill one); stopped in close()."""

    def __init__(self, tmp: Path, over: dict, clock: str = "realtime", extra_plant=(), extra_ap=(),
                 scenario: Path = SC):
        self.tmp = tmp
        ep = f"tcp/127.0.0.1:{free_port()}"
        common = [str(scenario), "--clock", clock, "--out", str(tmp), "--endpoint", ep,
                  "--overrides", json.dumps(over)]
        self.procs: dict[str, subprocess.Popen] = {}
        for name, mod, extra in (("plant", "plant_sim", extra_plant), ("autopilot", "autopilot", extra_ap)):
            f = open(tmp / f"{name}.log", "w")
            self.procs[name] = subprocess.Popen([sys.executable, "-m", mod, *common, *extra], stdout=f,
                                                stderr=subprocess.STDOUT, start_new_session=True)
            f.close()

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()

    def wait_log(self, name: str, text: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log(name):
                return True
            time.sleep(0.05)
        return False

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.terminate()
        for p in self.procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_killing_the_autopilot_makes_the_plant_zero_thrust_within_its_timeout(tmp_path):
    """A 5 s realtime run (was 8 s): the kill comes 2 s after the start, so the plant's last
    ~2.5 s (8 cmd timeouts long) show the thrust zeroed and held at zero."""
    over = {"duration": 5.0, "reference": {"t_ramp": 2.0}}
    # --no-mcap: the plant's npz chunks hold the time of the command held (cmd_t) per step
    st = Stack(tmp_path, over, extra_plant=["--cmd-timeout", "0.3", "--no-mcap"])
    try:
        assert st.wait_log("autopilot", "start:", 60.0)
        time.sleep(2.0)
        st.procs["autopilot"].kill()
        assert st.procs["plant"].wait(timeout=30) == 0                # the plant keeps running
    finally:
        st.close()
    pl = read_log(tmp_path, "plant")
    ps = json.loads((tmp_path / "plant_stats.json").read_text())
    assert ps["cmd_timeouts"] == 1 and "thrust zeroed" in st.log("plant")
    u, t = pl["u"], pl["t"]
    t_last_cmd = np.nanmax(pl["cmd_t"])                               # the last command received
    zero = np.all(u == 0, axis=1)
    t_zero = t[np.flatnonzero(zero & (t > t_last_cmd))[0]]
    assert np.any(u[(t > 1.0) & (t < t_last_cmd)] != 0)               # it was thrusting before
    assert t_zero - t_last_cmd <= 0.3 + 0.25                          # within the timeout (+ stall)
    assert np.all(zero[t > t_zero])                                   # and stays zero


def test_killing_the_plant_makes_the_autopilot_report_sensor_loss_and_go_safe(tmp_path):
    over = {"duration": 60.0, "reference": {"t_ramp": 2.0}}
    st = Stack(tmp_path, over, extra_ap=["--sensor-timeout", "0.5"])
    try:
        assert st.wait_log("autopilot", "start:", 60.0)
        time.sleep(1.5)
        t_kill = time.monotonic()
        st.procs["plant"].kill()
        assert st.wait_log("autopilot", "SAFE: sensor loss", 5.0)
        assert time.monotonic() - t_kill < 0.5 + 1.0
        assert st.procs["autopilot"].poll() is None                   # still running, safe
        st.procs["autopilot"].terminate()
        st.procs["autopilot"].wait(timeout=10)
    finally:
        st.close()
    ast = json.loads((tmp_path / "autopilot_stats.json").read_text())
    assert ast["safe_events"] == 1


# 4. Garbage on the bus ------------------------------------------------------------------
def _zenoh_garbage(endpoint: str, stop: threading.Event, counts: dict) -> None:
    """Random bytes, NaN payloads, wrong versions / vehicles on every key (bounded)."""
    from auv.bus.wire import HEADER, SPECS, VERSION, key
    from auv.bus.zenoh_transport import open_session
    rng = np.random.default_rng(7)
    with open_session(endpoint, listen=False, timeout_s=120.0) as s:
        pubs = {k: s.declare_publisher(key(0, k)) for k in SPECS}
        n = 0
        while not stop.is_set() and n < 20000:
            for kind, pub in pubs.items():
                sp = SPECS[kind]
                r = int(rng.integers(6))
                t, body = 0.0, rng.normal(size=sp.length(4))
                ver, veh = VERSION, 0
                if r == 1:
                    body[:] = np.nan                             # non-finite values
                elif r == 2:
                    ver = VERSION + 1                            # another protocol version
                elif r == 3:
                    veh = 9                                      # another vehicle
                elif r == 4:
                    body *= 1e7                                  # right header, values out of range
                elif r == 5:
                    t = 1e6 + float(rng.random())                # from the far future
                data = rng.bytes(int(rng.integers(0, 200))) if r == 0 else \
                    HEADER.pack(ver, sp.type_id, veh, 0, int(rng.integers(1, 2 ** 31)), t) + body.tobytes()
                pub.put(data)
                n += 1
            time.sleep(0.001)
        counts["sent"] = n


def test_garbage_on_every_zenoh_key_is_counted_and_changes_nothing_in_lockstep(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    stop, counts = threading.Event(), {}
    inj = threading.Thread(target=_zenoh_garbage, args=(ep, stop, counts))
    try:
        inj.start()                                   # connects once the plant listens
        run_stack(tmp_path, endpoint=ep)
    finally:
        stop.set()
        inj.join(timeout=30)
    pl, al, ps, ast = logs(tmp_path)
    assert counts["sent"] > 1000
    bad_ap = sum(v for c in ast["rx"].values() for k, v in c.items() if k != "ok")
    bad_pl = sum(v for c in ps["rx"].values() for k, v in c.items() if k != "ok")
    assert bad_ap > 500 and bad_pl > 100, (ast["rx"], ps["rx"])
    reasons = {r for c in ast["rx"].values() for r in c}
    assert {"size", "nonfinite", "version", "vehicle", "range", "future"} <= reasons, ast["rx"]
    _, res = batch(SHORT)
    assert np.array_equal(pl["x"], plant_states(res))              # identical to the clean run
    assert np.array_equal(al["u_cmd"], res.log["u_cmd"])


def test_random_frames_on_every_can_id_are_counted_and_the_run_completes(tmp_path, can_short):
    import can

    from auv.bus.can_layout import LAYOUT
    port = free_port()
    srv = subprocess.Popen([sys.executable, "-m", "can_remote", "-i", "virtual", "-c", "auv0",
                            "-H", "127.0.0.1", "-p", str(port)], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, start_new_session=True)
    stop = threading.Event()
    sent = {"n": 0}

    def inject():
        rng = np.random.default_rng(11)
        ids = [f.base_id for f in LAYOUT.values()] + [0x7FF, 0x001, 0x333]
        deadline = time.monotonic() + 20
        while True:
            try:
                bus = can.Bus(interface="remote", channel=f"ws://127.0.0.1:{port}/")
                break
            except Exception:
                if time.monotonic() > deadline:
                    return
                time.sleep(0.1)
        try:
            while not stop.is_set() and sent["n"] < 5000:
                fid = int(rng.choice(ids)) | int(rng.integers(0, 2))     # own and another vehicle
                bus.send(can.Message(arbitration_id=fid, is_extended_id=False,
                                     data=rng.bytes(int(rng.integers(0, 9)))))
                sent["n"] += 1
                time.sleep(0.004)
        finally:
            bus.shutdown()

    inj = threading.Thread(target=inject)
    try:
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            try:
                import socket
                with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                    break
            except OSError:
                time.sleep(0.05)
        inj.start()
        rcs = launch(SC, tmp_path, "can", "lockstep", SHORT, timeout=300, echo=lambda *_: None,
                     can_port=port)
        assert rcs["plant"] == 0 and rcs["autopilot"] == 0, rcs
    finally:
        stop.set()
        inj.join(timeout=30)
        srv.terminate()
        srv.wait(timeout=10)
    pl, al, ps, ast = logs(tmp_path)
    assert sent["n"] > 500
    bad_ap = sum(v for c in ast["rx"].values() for k, v in c.items() if k != "ok")
    bad_pl = sum(v for c in ps["rx"].values() for k, v in c.items() if k != "ok")
    assert bad_ap > 100 and bad_pl > 50, (ast["rx"], ps["rx"])
    clean = can_short                 # the same run without the injected frames
    cl, cal, _, _ = logs(clean)
    lost = ast["lockstep_missing"] + sum(ast["rx"].get(k, {}).get("incomplete", 0)
                                         for k in ("ins", "depth", "beacon"))
    if lost == 0:                     # no real message was hit: the same computation
        assert np.array_equal(pl["x"], cl["x"]) and np.array_equal(al["u_cmd"], cal["u_cmd"])
    else:                             # a random frame that lands inside a live multiplexed
        # message drops it (CAN has no source authentication): the tracking stays that of
        # the clean run
        sc = load_scenario(SC, SHORT)
        from auv.hil.launcher import collect
        a, b = collect(sc, tmp_path)["metrics"], collect(sc, clean)["metrics"]
        assert a["rms_pos_error_m"] == pytest.approx(b["rms_pos_error_m"], rel=0.05)


# 5. The launcher cleans up ----------------------------------------------------------------
def test_launcher_leaves_no_child_after_success_and_after_a_child_failure(tmp_path):
    me = psutil.Process()
    # children this test process had before (e.g. multiprocessing's resource tracker, which an
    # earlier test's Dask cluster starts and which lives as long as this process) are not ours
    before = {p.pid for p in me.children(recursive=True)}
    seen: set[int] = set()
    stop = threading.Event()

    def watch():
        while not stop.is_set():
            seen.update(p.pid for p in me.children(recursive=True) if p.pid not in before)
            time.sleep(0.05)

    w = threading.Thread(target=watch)
    w.start()
    try:
        run_stack(tmp_path / "ok", over={"duration": 6.0, "reference": {"t_ramp": 2.0}})
        rcs = launch(SC, tmp_path / "bad", "zenoh", "lockstep", {"duration": 6.0, "reference": {"t_ramp": 2.0}},
                     timeout=60, echo=lambda *_: None, extra_autopilot=["--rate", "5000"])
    finally:
        stop.set()
        w.join()
    assert rcs["autopilot"] == 2 and rcs["plant"] != 0                 # failed, and said so
    assert len(seen) >= 4
    assert no_stack_processes(sorted(seen))


def test_launcher_stops_every_child_on_ctrl_c(tmp_path):
    cmd = [sys.executable, "-m", "auv.cli", "hil", str(SC), "--clock", "realtime", "--duration", "60",
           "--set", json.dumps({"reference": {"t_ramp": 2.0}}), "--out", str(tmp_path), "--no-plots",
           "--transport", "can"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=ROOT,
                         start_new_session=True)
    kids: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        log = tmp_path / "autopilot.log"
        while time.monotonic() < deadline and not (log.exists() and "start:" in log.read_text()):
            kids.update(c.pid for c in psutil.Process(p.pid).children(recursive=True))
            time.sleep(0.1)
        kids.update(c.pid for c in psutil.Process(p.pid).children(recursive=True))
        assert len(kids) >= 3                                          # CAN server, plant, autopilot
        os.kill(p.pid, signal.SIGINT)                                  # Ctrl-C
        try:
            out, _ = p.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            logs_ = {f.name: f.read_text()[-800:] for f in tmp_path.glob("*.log")}
            alive = [(k, psutil.Process(k).cmdline()[:4]) for k in kids if psutil.pid_exists(k)]
            raise AssertionError(f"launcher still running 60 s after Ctrl-C; alive {alive}; {logs_}")
        survivors = [k for k in kids if not no_stack_processes([k])]  # before any cleanup here
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        for k in kids:
            if psutil.pid_exists(k):
                os.kill(k, signal.SIGKILL)
    assert p.returncode != 0 and b"interrupted" in out
    assert survivors == []


# 6. Memory stays flat over a long run -------------------------------------------------------
def test_memory_stays_flat_over_5_minutes_of_lockstep(tmp_path):
    """15 000 control ticks with each process writing its MCAP log as it goes (rows packed
    every 0.2 s, the chunk in progress on disk every second): RSS after warm-up and at the end
    differ by < 10 MB. Measured over these 300 s: 3.0 MB (plant) and 1.4 MB (autopilot). A log
    kept whole in memory grows about 32 MB (plant) and 16 MB (autopilot) over the same
    windows (measured with the former npz log unchunked), so such a regression fails."""
    over = {"duration": 300.0, "reference": {"t_ramp": 60.0}}
    me = psutil.Process()
    rss: dict[int, list[float]] = {}
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            for c in me.children(recursive=True):
                try:
                    rss.setdefault(c.pid, []).append(c.memory_info().rss / 2 ** 20)
                except psutil.Error:
                    pass
            time.sleep(0.5)

    w = threading.Thread(target=sample)
    w.start()
    try:
        run_stack(tmp_path, over=over, timeout=400)
    finally:
        stop.set()
        w.join()
    ps = json.loads((tmp_path / "plant_stats.json").read_text())
    assert ps["sim_time_s"] == pytest.approx(300.0)
    for pid, series in rss.items():
        if len(series) < 20:
            continue
        a = np.array(series)
        q = len(a) // 4
        growth = a[-q:].max() - a[q:2 * q].max()                      # after warm-up vs the end
        print(f"pid {pid}: RSS after warm-up {a[q:2 * q].max():.1f} MB, at the end {a[-q:].max():.1f} MB")
        # an unchunked log: 31.7 / 16.2 MB between the windows here (docstring)
        assert growth < 10.0, (pid, a[q:2 * q].max(), a[-q:].max())
