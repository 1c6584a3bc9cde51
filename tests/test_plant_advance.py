"""``Plant.advance(u, n)``: n plant steps in one compiled call are n calls of ``step``, bit for
bit (state, time, the current's Gauss-Markov bias and its block of unit normals, the battery),
also across the end of a block of normals, with thruster failures and after a bad command."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from auv.scenario import load_scenario
from plant_sim.build import build_plant
from plant_sim.plant import PlantDiverged

ROOT = Path(__file__).resolve().parents[1]
FIELD = ROOT / "configs" / "scenarios" / "field.yaml"       # GM current, battery, lagged thrusters


def _pair():
    sc = load_scenario(FIELD)
    a, b = build_plant(sc), build_plant(sc)
    assert a.battery is not None and not a.current._idle      # what the test is about
    return a, b


def _same(a, b) -> None:
    assert a.t == b.t and a._k == b._k
    assert np.array_equal(a.x, b.x)
    assert np.array_equal(a.current.b, b.current.b)
    assert a.current._gm._i == b.current._gm._i
    assert a.battery.consumed_ah == b.battery.consumed_ah and a.battery.power == b.battery.power
    sa, sb = a.state, b.state
    for f in ("position", "quaternion", "euler", "nu", "thrust", "tau", "b"):
        assert np.array_equal(getattr(sa, f), getattr(sb, f)), f


def _twins_at_surge(surge: float):
    """Two plants two steps in (one by ``advance``, one by ``step``), then set to a surge
    velocity; and the command they held."""
    a, b = _pair()
    u = np.ones(a.n_u)
    a.advance(u, 2)
    b.step(u)
    b.step(u)
    x = a.x.copy()
    x[7] = surge
    a.x, b.x = x, x.copy()
    return a, b, u


def test_n_steps_in_one_call_are_n_steps():
    a, b = _pair()
    rng = np.random.default_rng(7)
    done, blocks_seen = 0, set()
    while done < 2600:                                # past two blocks of 1024 normals
        u = rng.normal(0.0, 8.0, a.n_u)
        n = int(rng.integers(1, 10))
        if done > 1200 and rng.random() < 0.2:        # a failed thruster for a while
            mask = np.ones(a.n_u)
            mask[int(rng.integers(a.n_u))] = 0.0
            a.thruster_mask = b.thruster_mask = mask
        left = n
        while left:
            Y = a.advance(u, left)
            m = Y.shape[0]
            assert 1 <= m <= left
            assert np.array_equal(a.times(m)[-1:], [a.t])
            for _ in range(m):
                b.step(u)
            assert np.array_equal(Y[-1, :a.x.size], b.x)
            left -= m
        done += n
        blocks_seen.add(id(a.current._gm._noise))
        _same(a, b)
    assert len(blocks_seen) >= 3                      # the block boundary was crossed


def test_the_rows_are_each_steps_truth():
    a, b = _pair()
    u = np.array([5.0, -3.0, 4.0, 2.0])
    Y = a.advance(u, 4)
    nx = a.x.size
    for j in range(4):
        b.step(u)
        st = b.state
        assert np.array_equal(Y[j, :nx], b.x)
        assert np.array_equal(Y[j, nx:nx + 3], st.euler)
        assert np.array_equal(Y[j, nx + 3:nx + 9], st.tau)
        assert np.array_equal(Y[j, nx + 9:nx + 15], st.b)
    assert np.array_equal(a.times(4), [b._t0 + k * b.dt for k in range(1, 5)])


def test_a_bad_command_applies_nothing():
    a, b = _pair()
    a.advance(np.ones(a.n_u), 3)
    x, t = a.x.copy(), a.t
    with pytest.raises(ValueError, match="NaN or inf"):
        a.advance(np.array([1.0, np.nan, 0.0, 0.0]), 5)
    assert a.t == t and np.array_equal(a.x, x)


def test_a_diverging_step_raises_where_step_would():
    """A state made non-finite mid-run: the call that meets it raises, with what step says."""
    a, b, u = _twins_at_surge(np.inf)                 # the next step diverges
    with pytest.raises(PlantDiverged) as ea:
        a.advance(u, 4)
    with pytest.raises(PlantDiverged) as eb:
        b.step(u)
    assert str(ea.value) == str(eb.value)


@pytest.mark.parametrize("tol", [1e-9, 0.0])
def test_steps_until_is_the_first_step_at_or_after_a_time(tol):
    a, _ = _pair()
    a.advance(np.zeros(a.n_u), 7)
    rng = np.random.default_rng(3)
    dt = a.dt
    for t_next in np.r_[a.t + rng.uniform(-0.01, 0.2, 400), a.t + dt * np.arange(1, 30)]:
        j = a.steps_until(float(t_next), tol)
        at = lambda k: a._t0 + (a._k + k) * dt + tol >= t_next   # noqa: E731
        assert j >= 1 and at(j)
        assert j == 1 or not at(j - 1), (t_next, j)
    assert a.steps_until(np.inf) > 10 ** 8


def test_the_states_of_the_rows_are_what_state_said():
    a, b = _pair()
    u = np.array([6.0, 1.0, -2.0, 3.0])
    sts = a.states(a.advance(u, 5))
    for st in sts:
        b.step(u)
        want = b.state
        assert st.t == want.t
        for f in ("position", "quaternion", "euler", "nu", "thrust", "tau", "b"):
            assert np.array_equal(getattr(st, f), getattr(want, f)), f


def test_a_step_diverging_inside_the_window_ends_it_there():
    """A surge of 1e10 m/s: the first step stays finite, the second does not. The call applies
    the first and stops; the next call raises as the second single step does."""
    a, b, u = _twins_at_surge(1e10)
    Y = a.advance(u, 6)
    assert Y.shape[0] == 1                            # (found by a scan; the second step overflows)
    b.step(u)
    _same(a, b)
    with pytest.raises(PlantDiverged) as ea:
        a.advance(u, 5)
    with pytest.raises(PlantDiverged) as eb:
        b.step(u)
    assert str(ea.value) == str(eb.value)
    _same(a, b)
