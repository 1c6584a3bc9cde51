"""Mission guidance on the underactuated PCH law (ch5_circle's vehicle, gains and current):
waypoint legs reached in order, a loiter held, and station keeping at the end without the
LOS flip (issue 8: "the line-of-sight law must not flip when the reference stops")."""
from __future__ import annotations

import numpy as np
import pytest

from autopilot.core import MemoryLog
from autopilot.factory import build_autopilot
from autopilot.guidance.los import LineOfSight
from autopilot.guidance.mission import HoldGuidance, Leg, MissionGuidance
from batch.run import build_plant
from batch.scenario import load_scenario
from plant_sim.simulate import simulate
from tests.conftest import ROOT

SC = ROOT / "configs" / "scenarios" / "ch5_circle.yaml"


def fly(guidance, duration: float, start=(0.0, 0.0, 10.0), on_tick=None):
    sc = load_scenario(SC, {"duration": duration, "initial": {"position": list(start), "euler_deg": [0, 0, 0]}})
    ap = build_autopilot(sc, MemoryLog())
    ap.guidance = guidance

    def cmd(t, s):
        u = ap.step(t, (s.eta, s.nu))
        if on_tick is not None:
            on_tick(t)
        return u
    return simulate(build_plant(sc), duration, cmd, control_dt=1.0 / sc.control_rate)


def test_a_square_mission_is_flown_in_order_with_a_loiter_then_station_is_kept():
    pts = [[40, 0, 10], [40, 40, 15], [0, 40, 15], [0, 0, 10]]
    legs = [Leg(np.array(p, float), 1.0, 30.0 if i == 1 else 0.0, seq=i + 1) for i, p in enumerate(pts)]
    g = MissionGuidance(legs, np.array([0.0, 0.0, 10.0]), LineOfSight(3.0, 0.5))
    seen: list[tuple[float, int]] = []
    res = fly(g, 500.0, on_tick=lambda t: seen.append((t, g.reached_seq)))
    S = np.array(seen)
    t_reached = [S[S[:, 1] >= k, 0].min() for k in range(1, 5)]      # in order: 1, 2, 3, 4
    assert np.all(np.diff(t_reached) > 0) and g.complete
    for k, t_k in enumerate(t_reached):                              # within the acceptance radius
        i = np.searchsorted(res.t, t_k)
        assert np.linalg.norm(res.position[i] - pts[k]) <= 2.0 + 0.05
    # item 2 (loiter 30 s) is reported only after 30 s near it
    near2 = np.linalg.norm(res.position - np.array(pts[1]), axis=1) <= 2.0
    assert t_reached[1] - res.t[np.argmax(near2)] >= 30.0 - 0.05
    hold = res.t > t_reached[3] + 20
    d = np.linalg.norm(res.position[hold, :2], axis=1)
    psi = np.unwrap(res.euler[hold, 2])
    assert d.max() < 5.0 + 1.5                                       # within r_out (+ overshoot)
    assert np.abs(res.position[hold, 2] - 10.0).max() < 0.5
    assert psi.max() - psi.min() < 2 * np.pi         # re-approach turns, no spinning (pure LOS: ~22 rad)
    assert np.abs(res.euler[hold, 0]).max() < 0.1


@pytest.mark.parametrize("radii,spins", [((2.0, 5.0), False), ((0.01, 0.02), True)],
                         ids=["hysteresis", "LOS at the point"])
def test_station_keeping_needs_the_frozen_heading(radii, spins):
    """Aiming LOS at the hold point itself (tiny radii) spins the vehicle; the frozen heading
    inside r_in does not."""
    res = fly(HoldGuidance(np.array([0.0, 0.0, 10.0]), *radii), 300.0, start=(3.0, -4.0, 10.0))
    m = res.t > 60
    psi = np.unwrap(res.euler[m, 2])
    assert (psi.max() - psi.min() > 4 * np.pi) == spins
    if not spins:
        assert np.linalg.norm(res.position[m, :2], axis=1).max() < 5.0 + 1.5


def test_mission_guidance_rejects_bad_input():
    with pytest.raises(ValueError, match="at least one leg"):
        MissionGuidance([], np.zeros(3), LineOfSight())
    with pytest.raises(ValueError, match="r_in < r_out"):
        HoldGuidance(np.zeros(3), 3.0, 2.0)
