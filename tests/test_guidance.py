"""Reference trajectories (derivatives, ramps) and the line-of-sight guidance (eqs 5.1-5.2)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.guidance import Helix, LineOfSight, SpeedProfile, Waypoints


@pytest.mark.parametrize("slope", [0.0, 0.1])
@pytest.mark.parametrize("t", [1.0, 19.9, 20.1, 100.0, 185.0, 199.0])
def test_helix_derivatives_are_consistent(slope, t):
    h = Helix((1.0, -2.0), 10.0, 5.0, slope, SpeedProfile(1.2, 20.0, 200.0), phase=0.3)
    e = 1e-5
    r, rp, rm = h(t), h(t + e), h(t - e)
    assert np.allclose((rp.eta - rm.eta) / (2 * e), r.eta_dot, atol=1e-6)
    assert np.allclose((rp.eta_dot - rm.eta_dot) / (2 * e), r.eta_ddot, atol=1e-6)
    assert np.allclose((rp.eta_ddot - rm.eta_ddot) / (2 * e), r.eta_dddot, atol=1e-6)


def test_speed_profile_ramps_smoothly():
    sp = SpeedProfile(1.5, 30.0, 300.0)
    assert sp(0.0)[1] == 0.0 and sp(300.0)[1] == 0.0
    assert sp(150.0)[1] == pytest.approx(1.5)
    ts = np.linspace(0, 300, 30001)
    v = np.array([sp(t)[1] for t in ts])
    a = np.array([sp(t)[2] for t in ts])
    j = np.array([sp(t)[3] for t in ts])
    assert np.abs(np.diff(v)).max() < 1e-3 and np.abs(np.diff(a)).max() < 1e-3
    assert np.abs(np.diff(j)).max() < 1e-2             # C^2 speed: the jerk is continuous too
    s_end = sp(300.0)[0]
    assert s_end == pytest.approx(np.trapezoid(v, ts), rel=1e-6)


def test_helix_descends_and_levels_off_at_the_bottom():
    h = Helix((0, 0), 20.0, 2.0, 0.1, SpeedProfile(1.0, 10.0, 2000.0), z_max=30.0)
    assert h(0.0).eta[2] == pytest.approx(2.0)
    assert h(100.0).eta[4] == pytest.approx(-math.atan(0.1))   # nose down while descending
    late = h(1500.0)
    assert late.eta[2] == pytest.approx(30.0) and late.eta_dot[2] == 0.0


def test_waypoints():
    wp = Waypoints(np.array([[0, 0, 5], [10, 0, 5], [10, 10, 8]]), speed=0.5)
    assert np.allclose(wp(0.0).eta[:3], [0, 0, 5])
    assert np.allclose(wp(20.0).eta[:3], [10, 0, 5])
    assert np.allclose(wp(20.0 + 2 * math.sqrt(109.0)).eta[:3], [10, 10, 8], atol=1e-9)
    assert wp(10.0).eta[5] == pytest.approx(0.0) and wp(30.0).eta[5] == pytest.approx(math.pi / 2)
    assert np.allclose(wp(1e6).eta_dot, 0.0)
    with pytest.raises(ValueError):
        Waypoints(np.array([[0, 0, 0], [0, 0, 0]]), 1.0)


def test_los_angles_and_quadrants():
    los = LineOfSight(look_ahead=0.0)
    p = np.zeros(3)
    z3 = np.zeros(3)
    th, ps = los(p, np.array([10.0, 10.0, 0.0]), z3, 0.0)
    assert ps == pytest.approx(math.pi / 4) and th == pytest.approx(0.0)
    th, ps = los(p, np.array([-10.0, 0.1, 0.0]), z3, 3.0)            # behind: atan2, not atan
    assert abs(ps) == pytest.approx(math.pi, abs=0.02)
    th, ps = los(p, np.array([10.0, 0.0, 10.0]), z3, 0.0)             # target deeper: nose down
    assert th == pytest.approx(-math.pi / 4)


def test_los_unwraps_next_to_the_vehicle_heading():
    los = LineOfSight(look_ahead=0.0)
    _, ps = los(np.zeros(3), np.array([-10.0, -0.1, 0.0]), np.zeros(3), psi_now=3.1 + 4 * math.pi)
    assert abs(ps - (3.1 + 4 * math.pi)) < math.pi                   # no 2 pi jump in the error


def test_los_guard_at_the_target():
    los = LineOfSight(look_ahead=0.0, min_distance=0.5)
    z3 = np.zeros(3)
    first = los(np.zeros(3), np.array([5.0, 5.0, 0.0]), z3, 0.0)
    held = los(np.array([5.0, 5.0, 0.0]), np.array([5.0, 5.0, 0.0]), z3, 0.0)   # on the target
    assert held == first and los.n_guarded == 1
    # with a look-ahead, a moving reference gives the direction of travel even on the point
    la = LineOfSight(look_ahead=3.0)
    th, ps = la(np.array([1.0, 1.0, 0.0]), np.array([1.0, 1.0, 0.0]), np.array([0.0, 1.0, 0.0]), 0.0)
    assert ps == pytest.approx(math.pi / 2) and th == pytest.approx(0.0)
    assert all(math.isfinite(a) for a in (th, ps))
