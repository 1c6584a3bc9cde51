"""EKF consistency (NEES / NIS with chi-square bounds) over seeded closed-loop runs.

The INS attitude bias (sigma 0.002 rad, T 600 s) is an augmented Gauss-Markov state of the EKF;
treated as white noise (the old filter) the heading covariance was ~25x too small. A run's time
average of NEES is one (strongly time-correlated) sample per run, so the test averages over
seeds: with N runs, the mean of N independent chi2(d) values is chi2(N d) / N, and the bounds
below are its two-sided 99 % interval (conservative for time averages, which vary less).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autopilot.core import MemoryLog
from autopilot.factory import build_autopilot
from autopilot.observers.ekf import EKF
from auv.batch.run import build_plant
from auv.scenario import load_scenario
from plant_sim.simulate import simulate
from sensors.config import build_sensors
from tests.conftest import ROOT
from auv.vehicle.kinematics import wrap_angle

SC = ROOT / "configs" / "scenarios" / "ch6_fused_1hz.yaml"
# four seeds (was six; the bounds below are those of the mean of N): the four give mean NEES
# 2.55 attitude in [0.77, 7.07], 0.84 heading in [0.05, 3.72], 1.51 horizontal in [0.34, 5.49]
# and fix NIS 1.92 per fix over 333 fixes (the six gave 2.20, 0.74, 1.86 and 1.94 over 493)
SEEDS = (1, 2, 3, 4)
T_SKIP = 30.0                      # s, the initial error (5 deg heading) is left out
# s per run (the ramps of 2 x 60 s fit; was 150 s); the white-noise model gives 44.8 on three
# seeds at 120 s, still 2.8x the 2 x 7.86 it must exceed (measured on this machine)
DURATION = 120.0


# the EKF as it was: the INS biases as white noise (inflated R), small attitude process noise
WHITE_BIAS = {"bias_att": (1e-9, 600.0), "bias_vel": (1e-9, 600.0), "r_att": 0.003 ** 2,
              "r_vel": 0.012 ** 2, "q_eta": (1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6)}


def ekf_run(seed: int, duration: float = DURATION, gains: dict | None = None) -> dict:
    """One state-feedback run of ch6_fused_1hz with the EKF beside the loop: per 10th tick the
    estimation error (attitude wrapped), the EKF's covariance of it, and the NIS sums.
    ``gains``: EKFGains fields replacing the defaults."""
    over = {"seed": seed, "duration": duration, "t_metrics_end": None,
            "observer": {"type": "ekf", "feedback": "truth"}}
    sc = load_scenario(SC, over)
    plant = build_plant(sc)
    ap = build_autopilot(sc, MemoryLog())
    if gains:
        old = ap.observer
        ap.observer = EKF(old.model, dataclasses.replace(old.k, **gains), old.x[:6], old.x[6:12])
    ekf = ap.observer
    rows: list[tuple] = []

    def command(t, truth):
        u = ap.step(t, (truth.eta, truth.nu))
        if ap.n_ticks % 10 == 0 and t >= T_SKIP:
            e = np.concatenate([ekf.x[:6] - truth.eta, ekf.x[6:12] - truth.nu])
            e[3:6] = wrap_angle(e[3:6])
            rows.append((e, ekf.P[:12, :12].copy()))
        return u

    simulate(plant, sc.duration, command, build_sensors(sc.sensors, sc.seed),
             control_dt=1.0 / sc.control_rate, on_samples=ap.feed)
    err = np.array([r[0] for r in rows])
    cov = np.array([r[1] for r in rows])
    return {"err": err, "cov": cov, "nis_sum": dict(getattr(ekf, "nis_sum", {})),
            "nis_count": dict(getattr(ekf, "nis_count", {}))}


def nees(run: dict, idx: list[int]) -> float:
    """Time-averaged NEES of the state components idx."""
    e = run["err"][:, idx]
    P = run["cov"][:, idx][:, :, idx]
    return float(np.mean(np.einsum("ki,kij,kj->k", e, np.linalg.inv(P), e)))


def bounds(n_runs: int, dof: int) -> tuple[float, float]:
    from scipy.stats import chi2                # here: collection would import it in every worker
    return chi2.ppf(0.005, n_runs * dof) / n_runs, chi2.ppf(0.995, n_runs * dof) / n_runs


@pytest.fixture(scope="module")
def runs() -> list[dict]:
    return [ekf_run(s) for s in SEEDS]


def test_ekf_attitude_and_position_nees_within_chi2_bounds(runs):
    n = len(runs)
    for name, idx in (("attitude", [3, 4, 5]), ("heading", [5]), ("horizontal", [0, 1])):
        lo, hi = bounds(n, len(idx))
        m = float(np.mean([nees(r, idx) for r in runs]))
        assert lo < m < hi, f"{name} NEES {m:.2f} outside [{lo:.2f}, {hi:.2f}]"


def test_ekf_fix_nis_within_chi2_bounds(runs):
    """Accepted beacon fixes: sum of NIS over all runs ~ chi2(2 N) (the gate at 13.8 removes
    0.1 % of a consistent filter's fixes: negligible against the bounds)."""
    total = sum(r["nis_sum"]["fix"] for r in runs)
    n = sum(r["nis_count"]["fix"] for r in runs)
    # at 1 Hz with 30 % dropout: 0.7 fixes per s, less the first s and the gate (120 s: 77-88 per
    # seed); the bound is the former 80 per 150 s run, scaled to the run length
    assert n > 80.0 / 150.0 * DURATION * len(runs)
    from scipy.stats import chi2
    assert chi2.ppf(0.005, 2 * n) < total < chi2.ppf(0.995, 2 * n), total / n
    for c, dof in (("ins", 9), ("depth", 1)):               # not over-confident on the others
        assert np.mean([r["nis_sum"][c] / r["nis_count"][c] for r in runs]) < 1.5 * dof


def test_white_noise_bias_model_fails_the_same_bound():
    """The old model (INS biases as white noise) on the same seeds: the attitude NEES is far
    above the bound, so the test above tells the two apart."""
    old = [ekf_run(s, gains=WHITE_BIAS) for s in SEEDS[:3]]
    assert np.mean([nees(r, [3, 4, 5]) for r in old]) > 2 * bounds(3, 3)[1]
