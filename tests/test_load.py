"""The realtime process stack under load: two busy-loop processes (pure Python ``while True:
pass``) take both cores while the plant and the autopilot run a short realtime run over zenoh.

The loops must keep their rate (the scheduler skips what a stall made it miss, and counts it,
auv/hil/clock.py), the plant must never time out a command, and the autopilot must never go to its
safe state. The busy processes are started with subprocess and killed by PID in the fixture's
teardown, also when the test fails; the whole test takes about 20-30 s of wall time.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time

import psutil
import pytest

from auv.hil.launcher import launch
from tests.test_hil import SC, check_realtime_loop

RATE, DURATION = 200.0, 8.0


@pytest.fixture
def two_busy_cores():
    """Two CPU-bound processes (one per core); yields their psutil handles."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"],
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
             for _ in range(2)]
    try:
        handles = [psutil.Process(p.pid) for p in procs]
        time.sleep(0.5)                                   # both running before the stack starts
        yield handles
    finally:
        for p in procs:
            p.kill()                                      # by PID
        for p in procs:
            p.wait(timeout=10)


@pytest.mark.realtime                  # rates measured: run alone, not beside the other workers
def test_realtime_loops_keep_their_rate_while_two_busy_processes_load_both_cores(tmp_path,
                                                                                two_busy_cores):
    over = {"duration": DURATION, "reference": {"t_ramp": 2.0}, "controller": {"rate": RATE}}
    cpu0 = sum(sum(h.cpu_times()[:2]) for h in two_busy_cores)
    t0 = time.monotonic()
    rcs = launch(SC, tmp_path, "zenoh", "realtime", over, timeout=90.0, echo=lambda *_: None)
    wall = time.monotonic() - t0
    cpu = sum(sum(h.cpu_times()[:2]) for h in two_busy_cores) - cpu0
    assert all(h.is_running() for h in two_busy_cores)
    # the load was real: together the busy loops had at least a third of a core all along
    # (about 1.5 of the 2 cores on an idle machine; 0.50 seen with the other test worker busy)
    assert cpu > 0.33 * wall, (cpu, wall)
    assert rcs["plant"] == 0 and rcs["autopilot"] == 0, (
        rcs, (tmp_path / "plant.log").read_text()[-2000:],
        (tmp_path / "autopilot.log").read_text()[-2000:])
    ps = json.loads((tmp_path / "plant_stats.json").read_text())
    ast = json.loads((tmp_path / "autopilot_stats.json").read_text())
    loop = ast["loop"]
    print(f"under load: autopilot {loop['rate_hz']:.2f} Hz ({loop['ticks']} ticks, "
          f"{loop['skipped_deadlines']} skipped), lateness p99 {loop['lateness_p99_ms']:.2f} ms, "
          f"max {loop['lateness_max_ms']:.1f} ms, overruns {loop['overruns']}; plant lateness "
          f"max {ps['loop']['lateness_max_ms']:.1f} ms; busy loops {cpu / wall:.2f} cores")
    assert loop["rate_hz"] >= 0.85 * RATE, loop
    check_realtime_loop(loop, RATE, DURATION)
    # the plant steps every dt of wall time (catching up after a stall, never skipping)
    assert ps["sim_time_s"] == pytest.approx(DURATION)
    assert ps["loop"]["skipped_deadlines"] == 0
    assert ps["loop"]["rate_hz"] == pytest.approx(1.0 / 0.005, rel=0.10)
    # nothing timed out: every command came within 0.5 s, sensors within 1 s
    assert ps["cmd_timeouts"] == 0 and ast["safe_events"] == 0
    assert ps["commands"] >= 0.85 * RATE * DURATION
