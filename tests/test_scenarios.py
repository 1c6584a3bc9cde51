"""The thesis' results, scenario by scenario (shortened runs of the shipped YAML files).

Bounds come from measured runs with a margin (README, "Results"); each would fail if the
method were wrong (e.g. a sign slip in eq 4.44/4.15, a broken LOS, an allocation losing yaw).
"""
from __future__ import annotations

import pytest

from batch.closed_loop import run_closed_loop
from batch.metrics import closed_loop_metrics
from batch.scenario import load_scenario
from tests.conftest import ROOT

S = ROOT / "configs" / "scenarios"


def run(name: str, **over):
    sc = load_scenario(S / f"{name}.yaml", over)
    res = run_closed_loop(sc)
    return closed_loop_metrics(sc, res), res


SHORT4 = {"duration": 120.0}


# 1. Chapter 4, stage 1 (fig 4.4) ---------------------------------------------------------
def test_stage1_nominal_literal_lags_tracking_form_does_not():
    lit, _ = run("ch4_stage1_circle", **SHORT4)
    trk, _ = run("ch4_stage1_tracking", **SHORT4)
    assert lit["stable"] and trk["stable"]
    assert 0.5 < lit["rms_pos_error_m"] < 1.5          # moving set-point regulator: lags ~1.1 m
    assert trk["rms_pos_error_m"] < 0.01


@pytest.mark.parametrize("name,bound", [("ch4_stage1_am50", 2.0), ("ch4_stage1_am80", 2.5),
                                        ("ch4_stage1_am500", 5.0)])
def test_stage1_added_mass_errors_stay_bounded_and_track(name, bound):
    m, res = run(name, **SHORT4)
    assert m["stable"] and m["controller_faults"] == 0
    assert m["rms_pos_error_m"] < bound
    assert m["max_abs_roll_rad_after_settle"] < 0.1


# 2. Chapter 4, stage 2 (fig 4.5) ---------------------------------------------------------
def test_stage2_l2_term_reduces_the_disturbance_error_a_little():
    base, _ = run("ch4_stage1_disturbed", **SHORT4)
    l2, _ = run("ch4_stage2_l2", **SHORT4)
    assert base["stable"] and l2["stable"]
    assert 0.05 < base["rms_pos_error_m"] < 0.3          # the bias really moves the vehicle
    assert l2["rms_pos_error_m"] < base["rms_pos_error_m"]
    assert l2["rms_pos_error_m"] > 0.9 * base["rms_pos_error_m"]   # ... but only by a few %


def test_stage2_thesis_gamma_needs_a_fast_loop():
    fast, _ = run("ch4_stage2_l2_gamma01", duration=60.0, reference={"t_ramp": 20.0})
    slow, _ = run("ch4_stage2_l2_gamma01", duration=60.0, reference={"t_ramp": 20.0},
                  controller={"rate": 50.0})
    assert fast["stable"] and fast["rms_pos_error_m"] < 0.3
    assert not slow["stable"]


# 3. Chapter 4, stage 3 (figs 4.6-4.8) ----------------------------------------------------
def test_stage3_literal_estimates_drift_tracking_form_bounded():
    lit, _ = run("ch4_stage3_adaptive", duration=150.0)
    trk, _ = run("ch4_stage3_adaptive_tracking", duration=150.0)
    dist, _ = run("ch4_stage3_adaptive_disturbed", duration=150.0)
    assert max(lit["theta_hat_max_abs"]) > 100.0          # remark 4.4 does not hold literally
    assert lit["rms_pos_error_m"] > 2.0                   # and tracking degrades
    assert max(trk["theta_hat_max_abs"]) < 1.0 and trk["rms_pos_error_m"] < 0.01
    assert 0.0 < trk["theta_hat_final"][0] < 0.3          # true extra surge drag 0.05 * 4.05
    assert dist["stable"] and max(dist["theta_hat_max_abs"]) < 10.0
    assert dist["rms_pos_error_m"] < 0.3


# 4. Chapter 5, horizontal circle (figs 5.5-5.8) ------------------------------------------
def test_underactuated_circle_converges_with_small_roll_and_thesis_thrust_levels():
    m, res = run("ch5_circle", duration=260.0, t_settle=100.0)
    assert m["stable"]
    assert m["rms_pos_error_m"] < 3.0 and m["max_pos_error_m"] < 4.0
    assert m["max_abs_roll_rad_after_settle"] < 0.15
    tail, vert = m["peak_thrust_after_settle_N"][:2], m["peak_thrust_after_settle_N"][2:]
    assert max(tail) < 50.0 and max(vert) < 10.0
    assert abs(res.sim.position[-1, 2] - 25.0) < 1.0     # depth held


# 5. Chapter 5, full-space spiral (figs 5.9-5.12) -----------------------------------------
def test_underactuated_spiral_tracks_in_depth():
    m, res = run("ch5_spiral", duration=300.0, t_metrics_end=None)
    assert m["stable"] and m["rms_pos_error_m"] < 3.0
    assert res.sim.position[-1, 2] > 20.0                  # it went down the helix
    assert m["max_abs_roll_rad_after_settle"] < 0.15


# 6. Chapter 5, PCH vs backstepping (figs 5.13-5.17) --------------------------------------
def test_pch_beats_backstepping_under_thesis_conditions():
    pch, _ = run("ch5_compare_pch", duration=200.0, t_metrics_end=None)
    bs, _ = run("ch5_compare_backstepping", duration=200.0, t_metrics_end=None)
    assert pch["stable"] and pch["rms_pos_error_m"] < 3.0
    assert (not bs["stable"]) or bs["rms_pos_error_m"] > 5 * pch["rms_pos_error_m"]
    assert max(bs["peak_command"]) > 10 * max(pch["peak_command"][:2])
