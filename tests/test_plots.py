"""Observer plots: estimation.png is written for an observer scenario, and the series it draws
are the estimation error (tested on the function that computes them, not on pixels)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from auv.batch.closed_loop import run_closed_loop
from auv.batch.metrics import closed_loop_metrics
from auv.batch.plots import estimation_series, plot_closed_loop
from auv.scenario import load_scenario
from tests.conftest import ROOT


def _synthetic():
    """Truth on a 0.005 s grid, ticks every 0.02 s, an estimate with a known error; yaw crosses
    +-pi (truth just below pi, estimate just above, i.e. wrapped to about -pi)."""
    t = np.arange(0.0, 2.0 + 1e-9, 0.005)
    pos = np.column_stack([t, 2 * t, 5 + 0 * t])
    eul = np.column_stack([0 * t, 0 * t, np.pi - 0.01 + 0 * t])
    nu = np.column_stack([1 + 0 * t, 0 * t, 0 * t, 0 * t, 0 * t, 0 * t])
    sim = SimpleNamespace(t=t, position=pos, euler=eul, nu=nu)
    tc = np.arange(0.0, 2.0 + 1e-9, 0.02)
    k = np.searchsorted(t, tc - 1e-9)
    err_eta = np.array([3.0, 4.0, -0.2, 0.01, -0.02, 0.03])
    est_eta = np.hstack([pos[k], eul[k]]) + err_eta
    est_eta[:, 5] = (est_eta[:, 5] + np.pi) % (2 * np.pi) - np.pi       # the observer wraps
    est_nu = nu[k] + np.array([0.1, -0.2, 0.3, 0, 0, 0])
    acc = np.zeros(len(tc), dtype=int)
    acc[50:] = 1
    acc[75:] = 2
    rej = np.zeros(len(tc), dtype=int)
    rej[60:] = 1
    log = {"t": tc, "est_eta": est_eta, "est_nu": est_nu, "fixes_accepted": acc, "fixes_rejected": rej}
    return SimpleNamespace(sim=sim, log=log), tc


def test_estimation_series_is_the_estimate_minus_the_truth():
    res, tc = _synthetic()
    e = estimation_series(res)
    assert np.allclose(e["horizontal"], 5.0)
    assert np.allclose(e["depth"], -0.2)
    assert np.allclose(e["roll"], 0.01) and np.allclose(e["pitch"], -0.02)
    assert np.allclose(e["yaw"], 0.03)                  # wrapped: not 0.03 - 2 pi
    assert np.allclose(e["u"], 0.1) and np.allclose(e["v"], -0.2) and np.allclose(e["w"], 0.3)
    assert np.allclose(e["speed"], np.sqrt(0.14))
    assert np.allclose(e["fix_accepted"], tc[[50, 75]]) and np.allclose(e["fix_rejected"], tc[[60]])


@pytest.fixture(scope="module")
def fused_run():
    sc = load_scenario(ROOT / "configs" / "scenarios" / "ch6_fused_1hz.yaml",
                       {"duration": 130.0, "t_settle": 30.0, "t_metrics_end": None})
    return sc, run_closed_loop(sc)


def test_estimation_plot_is_written_for_an_observer_scenario(fused_run, tmp_path):
    sc, res = fused_run
    paths = plot_closed_loop(res, tmp_path, sc.name)
    est = tmp_path / "estimation.png"
    assert est in paths and est.stat().st_size > 10_000


def test_estimation_series_of_a_run_matches_the_metrics_and_the_fix_counters(fused_run):
    sc, res = fused_run
    e = estimation_series(res)
    m = closed_loop_metrics(sc, res)
    w = e["t"] >= sc.t_settle
    assert np.sqrt(np.mean(e["horizontal"][w] ** 2)) == pytest.approx(m["est_rms_horiz_error_m"], rel=1e-9)
    assert np.sqrt(np.mean(e["depth"][w] ** 2)) == pytest.approx(m["est_rms_depth_error_m"], rel=1e-9)
    assert np.abs(e["yaw"]).max() < 0.2                  # a circle: yaw wraps, its error does not
    # one fix per tick at most at 1 Hz: every fix taken / rejected is marked once
    assert len(e["fix_accepted"]) == res.counters["accepted_fixes"] > 50
    assert len(e["fix_rejected"]) == res.counters["rejected_fixes"]


# ---------------------------------------------------------------- long series, thinned to draw

def _render(t, y, ylim):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3), dpi=85)         # about 400 px of axes, as a panel
    ax.plot(t, y, lw=0.8)
    ax.set_xlim(t[0], t[-1]), ax.set_ylim(*ylim)
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
    plt.close(fig)
    return img


def test_a_long_series_is_thinned_to_its_extremes_and_draws_the_same_line():
    """200 000 samples (a random walk with 20 spikes) drawn whole and from ``envelope``'s
    4 002: the first and last samples, every spike and the extremes of each run (the last
    runs too) are kept, and the two pictures differ in under 5 % of their pixels (the
    anti-aliasing of overlapping segments), most of those by a shade."""
    from auv.batch.plots import BINS, envelope
    rng = np.random.default_rng(0)
    t = np.arange(200_000) * 0.005
    spikes = np.zeros(t.size, bool)
    spikes[3:: 10_007] = True                                 # one in a run at most
    y = np.cumsum(rng.normal(size=t.size)) * 0.05 + 5 * np.sin(t / 30) + 20 * spikes
    y[1000:1010] = np.nan                                     # a gap stays a gap
    te, ye = envelope(t, y)
    assert len(te) <= 2 * BINS + 2 + 10 and np.all(np.diff(te) > 0)
    assert te[0] == t[0] and te[-1] == t[-1] and np.isnan(ye).sum() == 10
    assert set(np.flatnonzero(spikes)) <= set(np.searchsorted(t, te))
    assert np.nanmax(ye) == np.nanmax(y) and np.nanmin(ye) == np.nanmin(y)
    last = t > 0.95 * t[-1]                                   # the end is thinned like the rest
    assert np.nanmax(ye[te > 0.95 * t[-1]]) == np.nanmax(y[last])
    assert np.nanmin(ye[te > 0.95 * t[-1]]) == np.nanmin(y[last])
    assert abs(np.sum(te > 0.95 * t[-1]) / len(te) - 0.05) < 0.01
    lim = (np.nanmin(y) - 1, np.nanmax(y) + 1)
    d = np.abs(_render(t, y, lim) - _render(te, ye, lim)).max(axis=2)
    assert (d > 0).mean() < 0.05 and (d > 64).mean() < 0.01
    short = np.arange(100.0)
    assert envelope(short, short)[0] is short                 # a short series whole
