"""The process layer's parts on their own: loop statistics, the deadline scheduler, chunked
logs, the control-period check, and the autopilot object shared with the batch runner."""
from __future__ import annotations

import time

import numpy as np
import pytest

from auv.scenario import load_scenario
from auv.hil.clock import DeadlineScheduler, Histogram, LoopStats
from auv.hil.log import ChunkedLog, read_log
from plant_sim.simulate import control_steps
from tests.conftest import ROOT
from auv.vehicle.config import ConfigError

S = ROOT / "configs" / "scenarios"


def test_histogram_percentiles_match_numpy_within_one_bin(rng):
    x = rng.exponential(2e-3, size=20000)
    h = Histogram(res=1e-5)
    for v in x:
        h.add(float(v))
    for p in (50, 90, 99):
        assert h.percentile(p) == pytest.approx(np.percentile(x, p), abs=1.5e-5)
    assert h.max == pytest.approx(x.max())
    assert np.isnan(Histogram().percentile(50))


def test_loop_stats_rate_and_overruns():
    st = LoopStats(0.01)
    for k in range(101):
        st.tick(100.0 + 0.01 * k, late=0.0, compute=0.02 if k == 50 else 0.001)
    s = st.summary()
    assert s["rate_hz"] == pytest.approx(100.0) and s["overruns"] == 1 and s["ticks"] == 101


def _run_ticks(sch: DeadlineScheduler, n: int, work: dict[int, float]) -> list[float]:
    """n ticks of ``sch``; tick i sleeps ``work.get(i, 0)`` s; returns each tick's start."""
    starts = []
    for i in range(n):
        sch.wait()
        starts.append(time.monotonic())
        if i in work:
            time.sleep(work[i])
        sch.done()
    return starts


def test_deadline_scheduler_keeps_the_mean_rate_without_drift():
    """A tick less than a period late is run at once and the grid is kept: no drift, every
    deadline passed is a tick or a counted skip (a scheduling hiccup of this loaded machine
    may skip one; nothing is lost without being counted)."""
    sch = DeadlineScheduler(0.01)
    t0 = sch.t0
    starts = _run_ticks(sch, 200, {100: 0.014})          # tick 101 starts ~4 ms late
    st = sch.stats
    assert sch.k == st.ticks + st.skipped and st.ticks == 200
    assert 0.0 <= starts[-1] - (t0 + (sch.k - 1) * 0.01) < 0.05      # on the grid at the end
    assert st.skipped <= 5 and st.overruns >= 1
    assert st.lateness.max >= 0.003


def test_deadline_scheduler_skips_missed_deadlines_after_a_stall_instead_of_a_burst():
    """After the stall one tick runs at once, then the loop is back on its grid. The gap from
    that tick to the next grid point is anything in (0, 1) period (where in a period the stall
    ended), so one short gap is allowed, and one more after each further stall of the loaded
    machine (a gap over 1.5 periods: seen, 38 ms with three test workers on two cores); a burst
    would run the next 6 ticks back to back."""
    sch = DeadlineScheduler(0.01)
    starts = _run_ticks(sch, 10, {2: 0.3})               # a 0.3 s stall: 30 periods
    st = sch.stats
    assert 25 <= st.skipped <= 31 + 5
    assert sch.k == st.ticks + st.skipped
    assert st.lateness.max >= 0.28                        # the stall counted in full, once
    gaps = np.diff(starts[3:])
    assert np.sum(gaps < 0.004) <= 1 + np.sum(gaps > 0.015), gaps
    assert starts[-1] - starts[3] > 5 * 0.01, gaps        # 6 ticks spread over >= 5 periods


def test_deadline_scheduler_with_max_burst_catches_up_every_step():
    """The plant's setting: every missed step is run (simulation time stays wall time)."""
    sch = DeadlineScheduler(0.01, max_burst=10 ** 9)
    starts = _run_ticks(sch, 12, {2: 0.05})               # 5 periods missed
    assert sch.stats.skipped == 0 and sch.k == 12
    assert np.diff(starts[3:7]).min() < 0.004             # run back to back
    with pytest.raises(ValueError, match="max_burst"):
        DeadlineScheduler(0.01, max_burst=-1)


def test_chunked_log_round_trip_and_bounded_memory(tmp_path):
    log = ChunkedLog(tmp_path, "x", chunk_rows=7)
    for k in range(30):
        log.append(t=0.1 * k, v=np.array([k, 2 * k]))
        assert len(log._cols.get("t", [])) < 7    # never more than one chunk in memory
    log.close()
    assert len(list(tmp_path.glob("x.*.npz"))) == 5
    back = read_log(tmp_path, "x")
    assert np.array_equal(back["t"], 0.1 * np.arange(30)) and back["v"].shape == (30, 2)
    again = ChunkedLog(tmp_path, "x")             # a new run replaces the old log
    again.append(t=1.0, v=np.zeros(2))
    again.close()
    assert len(read_log(tmp_path, "x")["t"]) == 1
    with pytest.raises(FileNotFoundError):
        read_log(tmp_path, "nothing")


def test_chunked_log_rejects_changing_columns(tmp_path):
    log = ChunkedLog(tmp_path, "x", chunk_rows=10)
    log.append(a=1.0)
    with pytest.raises(ValueError, match="columns changed"):
        log.append(b=1.0)


def test_a_control_rate_that_does_not_divide_the_plant_rate_is_rejected():
    assert control_steps(0.02, 0.005) == 4
    with pytest.raises(ValueError, match="not a whole number of plant steps"):
        control_steps(1 / 300, 0.005)
    with pytest.raises(ConfigError, match=r"controller\.rate: .*300 Hz.*plant rate 200 Hz"):
        load_scenario(S / "ch5_circle.yaml", {"controller": {"rate": 300.0}})
    load_scenario(S / "ch5_circle.yaml", {"controller": {"rate": 100.0}})   # 2 steps: fine


def test_the_autopilot_never_reads_the_plant_in_output_feedback(monkeypatch):
    """In output feedback the batch runner gives the autopilot sensor samples only: the law
    is never handed the plant state, and the observer starts from the configured launch
    pose (the scenario's initial pose plus its initial error), not from the plant."""
    from autopilot.core import Autopilot
    from autopilot.factory import launch_pose
    from auv.batch.closed_loop import run_closed_loop
    calls = []
    real = Autopilot.step
    monkeypatch.setattr(Autopilot, "step", lambda self, t, feedback=None: (calls.append(feedback),
                                                                          real(self, t, feedback))[1])
    sc = load_scenario(S / "ch6_fused_1hz.yaml", {"duration": 10.0, "reference": {"t_ramp": 2.0}})
    res = run_closed_loop(sc)
    assert len(calls) == len(res.log["t"]) == 500 and all(f is None for f in calls)
    eta0, _ = launch_pose(sc)
    assert np.allclose(eta0[:3] - sc.position0, [0.0, 0.0, 1.0])        # initial_error.position
    truth_sc = load_scenario(S / "ch6_fused_1hz.yaml", {"duration": 10.0, "reference": {"t_ramp": 2.0},
                                                       "observer": {"feedback": "truth"}})
    calls.clear()
    run_closed_loop(truth_sc)
    assert all(f is not None for f in calls)                            # the state-feedback study


@pytest.mark.parametrize("name,over,rms,est", [
    # README "Results": full-length rows, printed to 3 significant digits
    ("ch5_spiral", {}, 2.08, None),
    ("ch6_fused_1hz", {}, 1.89, 0.08),
])
def test_the_readme_results_are_unchanged_by_the_autopilot_object(name, over, rms, est):
    from auv.batch.closed_loop import run_closed_loop
    from auv.batch.metrics import closed_loop_metrics
    sc = load_scenario(S / f"{name}.yaml", over)
    m = closed_loop_metrics(sc, run_closed_loop(sc))
    assert round(m["rms_pos_error_m"], 2) == rms
    if est is not None:
        assert round(m["est_rms_horiz_error_m"], 2) == est
