"""A killed process still leaves a run that reports: ``auv hil`` (lockstep, zenoh on loopback),
``kill -9`` of the autopilot (then of the plant) mid-run. The stack stops cleanly (no process
left), the MCAP files open in the ``mcap`` library's reader up to the kill (the killed
process loses at most about its last second: its recorder flushes the chunk in progress
every second), and ``auv report RUN_DIR`` gives the metrics of the part that ran, equal to
the batch run of that span (lockstep is the batch computation, bit for bit).

Every wait is bounded; every process is stopped by PID in a ``finally``.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
from mcap.reader import NonSeekingReader, make_reader

from auv.record.reader import read_run
from tests.conftest import ROOT

SC = ROOT / "configs" / "scenarios" / "ch6_fused_1hz.yaml"
DURATION = 900.0                  # s of sim time: the kill lands early
# as auv hil runs it, paced at SPEEDUP x real time: the kill lands about 60 s of sim time into
# the run (flat out it would be 150-250 s here, whose MCAP files, batch run and report cost
# 3x the CPU for the same property: a flush a second, whatever the speed); metrics from 20 s
# (not the scenario's 100 s): the report and the batch run it is compared with score spans that
# differ by the last second or so, which must not hold all of the window
OVER = {"reference": {"t_ramp": 5.0}, "controller": {"form": "bounded"}, "t_settle": 20.0}
SPEEDUP = 10.0
KILL_AFTER_S = 6.0                # s of wall time after the autopilot's "start:" (6 flushes)
FLUSH_SLACK_S = 2.5               # s of wall time the killed file may miss (1 s flush + margin)


def _alive(pids) -> list[int]:
    out = []
    for p in pids:
        try:
            if psutil.Process(p).status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def _messages(path: Path) -> tuple[dict[str, list[int]], str | None]:
    """log times per topic, as the mcap library's reader gives them up to the end or the cut:
    the seeking reader (``make_reader`` on a file: it reads the summary) for a file closed
    properly, else its stream reader (``NonSeekingReader``: a file cut by a kill has no
    summary or footer, and ends in the chunk that was being written)."""
    times: dict[str, list[int]] = {}
    err = None
    with open(path, "rb") as f:
        try:
            make_reader(f).get_summary()
            reader = make_reader(f)
        except Exception:
            f.seek(0)
            reader = NonSeekingReader(f)
        try:
            for _, ch, msg in reader.iter_messages(log_time_order=False):
                times.setdefault(ch.topic, []).append(msg.log_time)
        except Exception as exc:          # a file cut by the kill ends in a partial record
            err = f"{type(exc).__name__}: {exc}"
    return times, err


def _run_and_kill(out: Path, victim: str) -> tuple[float, subprocess.CompletedProcess]:
    """``auv hil`` in its own session; kill -9 ``victim`` (``autopilot`` or ``plant_sim``)
    KILL_AFTER_S after the run started. Returns (wall s from start to kill, launcher result)."""
    cmd = [sys.executable, "-m", "auv.cli", "hil", str(SC), "--duration", str(DURATION),
           "--set", json.dumps(OVER), "--out", str(out), "--no-plots", "--speedup", f"{SPEEDUP:g}"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=ROOT,
                         start_new_session=True)
    kids: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        log = out / "autopilot.log"
        while not (log.exists() and "start:" in log.read_text()):
            assert time.monotonic() < deadline and p.poll() is None, \
                (p.poll(), [(f.name, f.read_text()[-500:]) for f in out.glob("*.log")])
            kids.update(c.pid for c in psutil.Process(p.pid).children(recursive=True))
            time.sleep(0.1)
        t_start = time.monotonic()
        while time.monotonic() - t_start < KILL_AFTER_S:
            kids.update(c.pid for c in psutil.Process(p.pid).children(recursive=True))
            time.sleep(0.1)
        target = [c for c in psutil.Process(p.pid).children(recursive=True)
                  if c.cmdline()[1:3] == ["-m", victim]]
        assert len(target) == 1, [c.cmdline()[:3] for c in psutil.Process(p.pid).children()]
        assert p.poll() is None, "the run ended before the kill: make DURATION longer"
        os.kill(target[0].pid, signal.SIGKILL)
        t_kill = time.monotonic() - t_start
        try:
            stdout, _ = p.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"launcher still running 60 s after the kill; alive "
                                 f"{[(k, psutil.Process(k).cmdline()[:3]) for k in _alive(kids)]}")
        survivors = _alive(kids)                               # before any cleanup here
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
        for k in _alive(kids):
            os.kill(k, signal.SIGKILL)
    assert len(kids) >= 2 and survivors == [], survivors       # the stack stopped cleanly
    assert p.returncode != 0                                    # the launcher says it failed
    return t_kill, subprocess.CompletedProcess(cmd, p.returncode, stdout.decode(errors="replace"))


def _check(out: Path, killed: str, speed: float, t_kill: float) -> None:
    """The files open up to the kill, and ``auv report`` scores the part that ran."""
    files = {"plant": out / "plant.mcap", "autopilot": out / "autopilot.mcap"}
    got = {k: _messages(f) for k, f in files.items()}
    for role, (times, err) in got.items():
        assert (err is not None) == (role == killed), (role, err)   # only the killed one is cut
        for topic, ts in times.items():
            assert np.all(np.diff(ts) >= 0), topic                  # time order per topic
    pl, ap = got["plant"][0], got["autopilot"][0]
    t_truth = pl["/truth"][-1] / 1e9
    t_cmd = ap["/command"][-1] / 1e9
    assert t_truth < DURATION - 1 and t_cmd < DURATION - 1           # the kill was mid-run
    # the stack ran to the later of the two; the killed file has all but ~ its last second
    t_ran = max(t_truth, t_cmd)
    t_kept = t_cmd if killed == "autopilot" else t_truth
    assert t_ran > 0.5 * speed * t_kill, (t_ran, speed, t_kill)      # it ran, at its speed
    print(f"{killed} killed {t_kill:.1f} s after the start: ran to {t_ran:.2f} s of sim time, its "
          f"file has {t_kept:.2f} s ({speed:.1f}x real time: {(t_ran - t_kept) / speed:.2f} s of wall lost)")
    assert t_kept >= t_ran - FLUSH_SLACK_S * speed - 1.0, (t_kept, t_ran, speed)
    # one message per tick per per-tick topic, on the part that is there
    n = len(ap["/command"])
    assert len(ap["/estimate"]) >= n - 1 and len(ap["/reference"]) >= n - 1 and n > 100
    assert abs(n - 50.0 * t_cmd) <= 2                                # 50 Hz ticks
    rep = subprocess.run([sys.executable, "-m", "auv.cli", "report", str(out), "--no-plots",
                          "--metrics", str(out / "report.json")], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert rep.returncode == 0, rep.stdout[-2000:] + rep.stderr[-2000:]
    assert "cut short" in rep.stdout
    m = json.loads((out / "report.json").read_text())
    span = min(t_truth, t_cmd)
    assert m["sim_time_s"] == pytest.approx(t_truth) and m["sim_time_s"] >= 0.3 * t_ran
    # the part that ran is the batch computation of that span (lockstep is bit-identical)
    from auv.batch.closed_loop import run_closed_loop
    from auv.batch.metrics import closed_loop_metrics
    from auv.scenario import load_scenario
    data = read_run(files.values())
    sc = load_scenario(SC, {**OVER, "duration": DURATION})
    res = run_closed_loop(sc, duration=float(np.floor(span)))
    ref = closed_loop_metrics(sc, res)
    got_log = data.autopilot_log()
    k = len(res.log["t"])
    assert np.array_equal(got_log["u_cmd"][:k], res.log["u_cmd"])   # the same commands
    assert m["rms_pos_error_m"] == pytest.approx(ref["rms_pos_error_m"], rel=0.05, abs=0.05)
    assert np.isfinite(m["est_rms_horiz_error_m"])


@pytest.mark.parametrize("victim", ["autopilot", "plant_sim"])
def test_a_process_killed_mid_run_leaves_mcap_files_that_report(tmp_path, victim):
    t_kill, res = _run_and_kill(tmp_path, victim)
    killed = "plant" if victim == "plant_sim" else "autopilot"
    assert "failed" in res.stdout, res.stdout[-1500:]
    # the survivor's stats give the run's speed (s of sim per s of wall)
    if killed == "autopilot":
        ps = json.loads((tmp_path / "plant_stats.json").read_text())
        speed = ps["real_time_factor"]
    else:
        ast = json.loads((tmp_path / "autopilot_stats.json").read_text())
        speed = ast["loop"]["rate_hz"] / 50.0
    _check(tmp_path, killed, speed, t_kill)
