"""The speed rewrite of the autopilot object's own per-tick work and of the sensor models
(issue 15) changes no result: the sensors replay bit for bit what the code gave before
(``tests/sensor_replay.py``, recorded from 625a81c), the log arrays are those of a dict of
lists, and the lag, saturation and message types behave as before."""
from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from autopilot.core import Actuation, Autopilot, MemoryLog, ThrusterLag, fix_counts
from tests.conftest import ROOT
from auv.vehicle.messages import BeaconFix, DepthSample, GnssFix, InsSample, PlantState, PowerSample, ThrusterCommand, adopt

sys.path.insert(0, str(Path(__file__).parent))
import sensor_replay  # noqa: E402
from tests.references import recording, stand_in_warning  # noqa: E402

DATA = Path(__file__).parent / "data" / "sensor_replay.npz"


def test_the_sensors_replay_the_recorded_samples_bit_for_bit():
    """Bit for bit against the recording made on this kind of machine (tests/references.py);
    on a machine kind without one, within 1e-12 of max(|value|, 1)."""
    path, own = recording(DATA)
    old = dict(np.load(path))
    new = sensor_replay.run()
    assert sorted(old) == sorted(new)
    if not own and any(old[k].tobytes() != new[k].tobytes() for k in old):
        stand_in_warning(DATA, "python tests/record_references.py")
    for k in old:
        assert old[k].dtype == new[k].dtype and old[k].shape == new[k].shape, k
        if own:
            assert old[k].tobytes() == new[k].tobytes(), (k, np.nanmax(np.abs(old[k] - new[k])))
        else:
            np.testing.assert_allclose(new[k], old[k], rtol=0, atol=1e-12 * max(1.0, np.nanmax(np.abs(old[k]), initial=0.0)), err_msg=k)
    # the recording exercises what it is meant to: the INS bias blocks run out twice, every
    # kind releases samples, outages and bursts lose some
    assert len(old["default.ins"]) > 2048 and len(old["field.gnss"]) > 0
    counters = old["everything.counters"]
    i = sensor_replay.COUNTERS.index
    assert counters[:, i("n_outage")].sum() > 0 and counters[:, i("n_burst_dropped")].sum() > 0
    assert counters[:, i("n_outliers")].max() > 0 and counters[:, i("n_submerged")].max() > 0


class ListLog:
    """The dict-of-lists log the MemoryLog replaces (its arrays are the reference)."""

    def __init__(self) -> None:
        self._cols: dict[str, list] = {}

    def append(self, **row) -> None:
        for k, v in row.items():
            self._cols.setdefault(k, []).append(v)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.array(v) for k, v in self._cols.items() if v}


def _same(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        if a[k].dtype == object:
            assert all(x is y or x == y or (x != x and y != y) for x, y in zip(a[k], b[k])), k
        else:
            assert a[k].tobytes() == b[k].tobytes(), k


def test_memory_log_arrays_are_those_of_a_dict_of_lists():
    rng = np.random.default_rng(3)
    ref, log, fast = ListLog(), MemoryLog(), MemoryLog()
    keys = ("t", "x", "n")
    for i in range(3 * MemoryLog.BLOCK + 17):             # several blocks, growth
        row = {"t": 0.02 * i, "x": rng.normal(size=6), "n": i // 7}
        if i == 700:
            row["n"] = 2.5                                 # an int column becomes float
        if i >= 300:
            row["late"] = rng.normal(size=(2, 2))          # a column that starts later
        if i % 97 == 5:
            row["t"] = np.float64(row["t"])                # a numpy scalar among floats
        if i >= 1200:
            row["x"] = rng.normal(size=6).astype(np.float32)   # the dtype changes
        ref.append(**row)
        log.append(**row)
        if "late" in row:
            fast.append(**row)
        else:
            fast.append_row(keys, tuple(row.values()))
    _same(ref.arrays(), log.arrays())
    _same(ref.arrays(), fast.arrays())
    n = 3 * MemoryLog.BLOCK + 17
    assert log.arrays()["n"].dtype == np.float64 and log.arrays()["late"].shape == (n - 300, 2, 2)


def _arrays_or_error(log):
    try:
        return log.arrays()
    except ValueError as exc:            # a ragged column: np.array refuses it
        return type(exc)


@pytest.mark.parametrize("bad", [None, "text", [1.0, 2.0], 2 ** 70, True])
def test_memory_log_keeps_what_np_array_makes_of_odd_values(bad):
    for first in (False, True):
        ref, log = ListLog(), MemoryLog()
        for i in range(40):
            row = {"a": float(i), "b": np.arange(3.0) + i}
            if i == (0 if first else 21):
                row["a"] = bad
            ref.append(**row)
            log.append(**row)
        a, b = _arrays_or_error(ref), _arrays_or_error(log)
        if isinstance(a, dict):
            _same(a, b)
        else:
            assert a is b


def test_memory_log_arrays_are_copies_and_it_goes_on_after_them():
    log = MemoryLog()
    log.append(x=np.ones(2))
    a = log.arrays()
    a["x"][0, 0] = 5.0
    log.append(x=np.zeros(2))
    assert log.arrays()["x"].tolist() == [[1.0, 1.0], [0.0, 0.0]]


def _thrusters():
    from auv.vehicle.model import VehicleModel, load_vehicle
    return VehicleModel(load_vehicle(ROOT / "configs" / "vehicles" / "mares.yaml")).params.thrusters


def test_thruster_lag_and_saturation_are_the_vector_formulas_bit_for_bit():
    thr = _thrusters()
    lag = ThrusterLag(thr, 0.02)
    f = np.zeros(thr.n)
    rng = np.random.default_rng(7)
    for k in range(500):
        u = rng.uniform(-2 * thr.f_max, 2 * thr.f_max, thr.n)
        if k % 50 == 3:
            u[1] = np.nan                       # NaN stays NaN through the saturation
        s = np.clip(u, thr.f_min, thr.f_max)    # the form before issue 15
        mean_ref = s + (f - s) * lag.w
        f = s + (f - s) * lag.a
        mean = lag.step(u)
        assert mean.tobytes() == mean_ref.tobytes() and lag.f.tobytes() == f.tobytes()
        assert thr.saturate(u).tobytes() == s.tobytes()
        if k % 50 == 3:                         # a NaN state: start again from zero
            lag.f = np.zeros(thr.n)
            f = np.zeros(thr.n)


def test_actuation_is_the_vector_form_bit_for_bit():
    from autopilot.allocation import PriorityAllocator
    thr = _thrusters()
    rng = np.random.default_rng(8)
    for ideal in (False, True):
        act = Actuation(thr, ideal, PriorityAllocator(thr, [0, 2, 4, 5]))
        lag = ThrusterLag(thr, 0.02)
        for _ in range(300):
            tau = rng.normal(0.0, 60.0, 6)
            u, applied = act.command(tau)
            f = act.allocate(tau)
            sat = np.clip(f, thr.f_min, thr.f_max)
            assert u.tobytes() == (thr.B_T @ f if ideal else f).tobytes()
            assert applied.tobytes() == (thr.B_T @ sat).tobytes()
            if not ideal:
                assert act.applied(u).tobytes() == (thr.B_T @ np.clip(u, thr.f_min, thr.f_max)).tobytes()
                assert act.applied(u, lag).shape == (6,)
    assert Actuation(thr, True, None).command(np.ones(6))[0].tolist() == [1.0] * 6


def _priority_before(alloc, tau: np.ndarray) -> np.ndarray:
    """``PriorityAllocator.__call__`` as it was on Python floats, before the compiled kernel."""
    P, want = alloc.pinv, tau.tolist()
    f_hi, f_lo = [], []
    for k in range(P.shape[0]):
        a = 0.0
        for c, r in enumerate(alloc.rows):
            if alloc._hi[c] and P[k, c] != 0.0:
                a += float(P[k, c]) * want[r]
        b = 0.0
        for c, r in enumerate(alloc.rows):
            if alloc._lo[c] and P[k, c] != 0.0:
                b += float(P[k, c]) * want[r]
        f_hi.append(a)
        f_lo.append(b)
    f = [a + b for a, b in zip(f_hi, f_lo)]
    if max(f) <= alloc.f_max and min(f) >= alloc.f_min:
        return np.array(f)
    s = 1.0
    for a, b in zip(f_hi, f_lo):
        if b > 1e-12:
            s = min(s, (alloc.f_max - a) / b)
        elif b < -1e-12:
            s = min(s, (alloc.f_min - a) / b)
    s = max(0.0, s)
    return np.array([a + s * b for a, b in zip(f_hi, f_lo)])


@pytest.mark.parametrize("compiled", [True, False])
def test_the_actuation_in_one_call_is_the_python_allocation_and_the_vector_lag_bit_for_bit(compiled):
    """``Actuation.actuate`` on thrusters (one compiled call: ``autopilot.actuation_kernel``,
    and the same function interpreted) against the Python float allocation it replaced and the
    vector formulas of the saturation, B_T products and the lag: every byte, over taus that fit,
    that saturate (the translational part scaled down) and that are not finite (zero command,
    counted by the autopilot), with each law's actuated set."""
    from autopilot import actuation_kernel as ak
    from autopilot.allocation import PriorityAllocator
    from auv import jit
    from auv.jit import interpreted
    thr = _thrusters()
    B, lo, hi = thr.B_T, thr.f_min, thr.f_max
    rng = np.random.default_rng(11)
    kernel = ak.actuate if compiled else interpreted(ak._actuate, _priority_forces=ak._priority_forces,
                                                     _saturated=ak._saturated, _times=ak._times)
    if compiled:                                 # compiled from the first call on (in this process)
        Actuation(thr, False, PriorityAllocator(thr, [0, 2, 4, 5])).actuate(np.zeros(6), ThrusterLag(thr, 0.02))
        PriorityAllocator(thr, [0, 2, 4, 5])(np.zeros(6))
        ak.actuate.wait()
        ak.priority_forces.wait()
    n_scaled = n_bad = 0
    for actuated in ([0, 2, 4, 5], [0, 4, 5], [0, 5]):
        alloc = PriorityAllocator(thr, actuated)
        act = Actuation(thr, False, alloc)
        lag = ThrusterLag(thr, 0.02)
        f = np.zeros(thr.n)
        for k in range(400):
            tau = rng.normal(0.0, [5.0, 60.0][k % 2], 6)
            if k % 97 == 5:
                tau[k % 6] = [np.inf, np.nan, 1e308][k % 3] * (1 if k % 2 else -1)
            if k % 97 == 6:
                tau[:] = 1e308                   # finite, but its allocation overflows
            want = _priority_before(alloc, tau)
            ok = math.isfinite(sum(want.tolist()))
            u_ref = want if ok else np.zeros(thr.n)
            applied_ref = B @ np.clip(u_ref, lo, hi) if ok else np.zeros(6)
            s = np.clip(u_ref, lo, hi)
            mean_ref = s + (f - s) * lag.w
            f = s + (f - s) * lag.a
            if compiled:
                u, applied, tau_obs, got_ok = act.actuate(tau, lag)
            else:
                u, applied, tau_obs, got_ok = kernel(tau, *act._fused, lag._f, lag.a, lag.w)
            assert got_ok == ok, (tau, want)
            assert u.tobytes() == u_ref.tobytes(), (tau, u, u_ref)
            assert applied.tobytes() == applied_ref.tobytes(), (tau, applied, applied_ref)
            assert tau_obs.tobytes() == (B @ mean_ref).tobytes(), (tau, tau_obs)
            assert lag.f.tobytes() == f.tobytes()
            assert alloc(tau).tobytes() == want.tobytes()
            n_bad += not ok
            n_scaled += ok and (np.isclose(want.max(), hi) or np.isclose(want.min(), lo))   # a thruster at its limit
    assert n_bad >= 12 and n_scaled >= 30, (n_bad, n_scaled)      # (measured: 21 and 38)
    if compiled and jit.mode() != "python":
        assert ak.actuate.fast is ak.actuate.disp and ak.priority_forces.fast is ak.priority_forces.disp


def test_a_read_only_or_float32_tau_is_actuated_without_a_new_compile():
    """A plugin law's tau that is read-only, float32 or strided is copied to the kernels' one
    array type: the same forces, and no second signature for numba to compile mid-run."""
    from autopilot import actuation_kernel as ak
    from autopilot.allocation import PriorityAllocator
    thr = _thrusters()
    act = Actuation(thr, False, PriorityAllocator(thr, [0, 2, 4, 5]))
    tau = np.array([30.0, 0.0, -8.0, 0.0, 2.0, 1.5])
    ref = act.actuate(tau.copy(), ThrusterLag(thr, 0.02))
    ro = tau.copy()
    ro.flags.writeable = False
    wide = np.zeros(12)
    wide[::2] = tau
    n_sigs = len(ak._actuate.signatures)
    for t in (ro, tau.astype(np.float32).astype(np.float64), wide[::2]):
        out = act.actuate(t, ThrusterLag(thr, 0.02))
        assert all(a.tobytes() == b.tobytes() for a, b in zip(out[:3], ref[:3])) and out[3] == ref[3]
    assert len(ak._actuate.signatures) == n_sigs


def test_an_ideal_actuator_and_the_pseudo_inverse_keep_the_python_actuation():
    """Without a lag (the ideal actuator) or without the priority allocation, ``actuate`` is
    ``command`` then ``applied``: the same bytes."""
    from autopilot.allocation import PriorityAllocator, PseudoInverse
    thr = _thrusters()
    rng = np.random.default_rng(12)
    for act, lag in ((Actuation(thr, True, PriorityAllocator(thr, [0, 2, 4, 5])), None),
                     (Actuation(thr, False, PseudoInverse(thr)), ThrusterLag(thr, 0.02)),
                     (Actuation(thr, True, None), None)):
        twin = ThrusterLag(thr, 0.02) if lag is not None else None
        for _ in range(100):
            tau = rng.normal(0.0, 40.0, 6)
            u, applied, tau_obs, ok = act.actuate(tau, lag)
            u_ref, applied_ref = act.command(tau)
            assert ok and u.tobytes() == u_ref.tobytes() and applied.tobytes() == applied_ref.tobytes()
            assert tau_obs.tobytes() == act.applied(u_ref, twin).tobytes()


def _autopilot(name: str, over: dict, log) -> tuple[Autopilot, object]:
    from auv.scenario import load_scenario
    from autopilot.factory import build_autopilot
    sc = load_scenario(ROOT / "configs" / "scenarios" / f"{name}.yaml", over)
    return build_autopilot(sc, log), sc


OBS = {"sensors": "../sensors/default.yaml", "observer": {"type": "fused", "feedback": "estimate"},
       "controller": {"form": "bounded"}}


@pytest.mark.parametrize("name, over", [("ch5_spiral", OBS), ("ch4_stage3_adaptive_disturbed", {}),
                                        ("ch6_pch_observer", {})])
def test_the_row_without_a_dict_is_the_row_with_one(name, over):
    """The same run logged through ``append_row`` (MemoryLog) and through ``append(**row)``
    (a sink without ``append_row``, as the process's chunked log was) gives the same arrays;
    the fix counts logged are the observer's counters()."""
    from auv.batch.closed_loop import run_closed_loop
    import auv.batch.closed_loop as cl
    seen = []
    real = cl.build_autopilot

    def build(sc, log):
        ap = real(sc, log)
        if ap.observer is not None:
            upd = ap.observer.update

            def update(*a):
                est = upd(*a)
                c = ap.observer.counters()
                seen.append((c.get("accepted_fixes", 0), c.get("rejected_fixes", 0)))
                return est
            ap.observer.update = update
        return ap
    sc = _autopilot(name, over, MemoryLog())[1]
    cl.build_autopilot = build
    try:
        res = run_closed_loop(sc, duration=30.0)
    finally:
        cl.build_autopilot = real
    ref = ListLog()
    ap, _ = _autopilot(name, over, ref)
    from plant_sim.simulate import simulate
    from auv.batch.run import build_plant
    from sensors.config import build_sensors
    from autopilot.factory import uses_estimate
    plant = build_plant(sc)
    sensors = build_sensors(sc.sensors, sc.seed, plant.battery) if sc.observer is not None else {}
    truth = ap.observer is None or not uses_estimate(sc)
    simulate(plant, 30.0, lambda t, x: ap.step(t, (x.eta, x.nu) if truth else None), sensors,
             control_dt=1.0 / sc.control_rate, on_samples=ap.feed)
    got = {k: v for k, v in res.log.items() if not k.startswith("battery_")}
    _same(ref.arrays(), got)
    if seen:
        assert got["fixes_accepted"].tolist() == [a for a, _ in seen]
        assert got["fixes_rejected"].tolist() == [r for _, r in seen]
        assert fix_counts(ap.observer) == (ap.observer.counters().get("accepted_fixes", 0),
                                           ap.observer.counters()["rejected_fixes"])
    if name == "ch5_spiral":
        assert "path_slip" in got and got["fixes_accepted"][-1] > 10
    if name.startswith("ch4"):
        assert got["theta_hat"].shape[0] == len(got["t"])


def test_messages_copy_their_arrays_read_only_and_keep_the_dataclass_api():
    e = np.array([0.1, 0.2, 0.3])
    s = InsSample(1.0, 1.5, e, [0.0, 1, 2], (1.0, 2.0, 3.0), e, seq=4)
    e[0] = 9.0
    assert s.euler[0] == 0.1 and s.omega.dtype == np.float64 and s.seq == 4 and s.kind == "ins"
    for a in (s.euler, s.omega, s.velocity, s.position_dr):
        with pytest.raises(ValueError):
            a[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.t_meas = 2.0
    r = dataclasses.replace(s, seq=5, velocity=[0.0, 0.0, 1.0])
    assert r.seq == 5 and r.velocity.tolist() == [0.0, 0.0, 1.0] and not r.velocity.flags.writeable
    assert BeaconFix(1.0, 2.0, [1, 2, 3], 0.2).position.dtype == np.float64
    assert GnssFix(t_meas=1.0, t_avail=2.0, position=e, sigma=1.5).kind == "gnss"
    assert ThrusterCommand(1.0, 3, [1, 2, 3, 4]).thrust.flags.writeable is False
    assert DepthSample(1.0, 1.0, 2.0) == DepthSample(t_meas=1.0, t_avail=1.0, depth=2.0)
    p = PowerSample(1.0, 1.0, 16.0, 3.0, 0.1, 0.9, 2, 1)
    assert (p.seq, p.vehicle, p.kind) == (2, 1, "power")
    st = PlantState(0.5, np.zeros(3), np.array([1.0, 0, 0, 0]), np.ones(3), np.arange(6.0),
                    np.zeros(4), np.zeros(6), np.zeros(6))
    assert st.eta.tolist() == [0, 0, 0, 1, 1, 1] and st.kind == "truth"
    for cls in (InsSample, DepthSample, BeaconFix, GnssFix, PowerSample, ThrusterCommand, PlantState):
        import inspect
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        fields = dataclasses.fields(cls)
        assert [p.name for p in params] == [f.name for f in fields], cls
        assert [p.default for p in params if p.default is not inspect.Parameter.empty] == \
            [f.default for f in fields if f.default is not dataclasses.MISSING], cls
    with pytest.raises(TypeError):
        InsSample(1.0, 1.0, e, e, e)                        # position_dr missing
    # adopt: the sensor models' maker that owns fresh arrays: the same message, its own arrays
    # made read-only instead of copied
    arrays = [np.array([0.1, 0.2, 0.3]) + k for k in range(4)]
    a = adopt(InsSample, t_meas=1.0, t_avail=1.5, euler=arrays[0], omega=arrays[1],
              velocity=arrays[2], position_dr=arrays[3])
    made = InsSample(1.0, 1.5, *arrays)
    for f in dataclasses.fields(InsSample):
        assert np.array_equal(getattr(a, f.name), getattr(made, f.name)), f.name
    assert (a.seq, a.vehicle, a.kind) == (0, 0, "ins")
    assert a.euler is arrays[0] and not any(x.flags.writeable for x in arrays)
    assert repr(a) == repr(InsSample(1.0, 1.5, *arrays))
