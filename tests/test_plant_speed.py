"""The fast plant step (one compiled call per step) computes what the plant always computed.

- Bit for bit: ``tests/plant_record.py`` records seeded runs (deep, breaching and floating,
  thrusters without a lag, the ideal actuator, a thruster failure and a current change,
  simulate() with the sensors, a clamped Gauss-Markov process alone) in a subprocess; the
  arrays' SHA-256 are compared with those recorded from the code before the change (625a81c,
  ``tests/data/plant_record_625a81c.json``, or the recording made on this kind of machine:
  tests/references.py), and, when a checkout of that code is at ``AUV_REFERENCE_TREE``
  (default /tmp/wt_head), with its arrays directly.
- The state message: fresh arrays at every call, the same values as the state vector.
- Speed: only a generous bound (the figures are printed by benchmarks/bench_plant.py).
"""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from plant_sim import CurrentConfig, Plant
from plant_sim.integrator import applied_tau, pack_params, plant_deriv, rk4_step
from auv.vehicle.kinematics import quat_to_euler
from auv.vehicle.messages import PlantState
from auv.vehicle.processes import GaussMarkov
from tests.references import array_stats, recording, stand_in_warning, stats_close

ROOT = Path(__file__).resolve().parents[1]
RECORDER = ROOT / "tests" / "plant_record.py"
REFERENCE = ROOT / "tests" / "data" / "plant_record_625a81c.json"
N_STEPS = 1500


def _record(tree: Path, out: Path) -> dict[str, np.ndarray]:
    subprocess.run([sys.executable, str(RECORDER), str(tree), str(out), str(N_STEPS)], check=True,
                   timeout=600, cwd=str(tree))
    with np.load(out) as d:
        return {k: d[k] for k in d.files}


def _sha(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


@pytest.fixture(scope="module")
def new_run(tmp_path_factory) -> dict[str, np.ndarray]:
    return _record(ROOT, tmp_path_factory.mktemp("plant") / "new.npz")


def test_every_recorded_array_is_bit_identical_to_the_code_before(new_run):
    path, own = recording(REFERENCE)
    ref = json.loads(path.read_text())
    assert ref["n_steps"] == N_STEPS
    assert set(new_run) == set(ref["sha256"])
    differ = [k for k, a in new_run.items() if _sha(a) != ref["sha256"][k]]
    if differ and not own:
        # another machine kind: the sums of a recording that kept them, within 1e-9
        stand_in_warning(REFERENCE, "python tests/record_references.py")
        kept = [json.loads(f.read_text()) for f in sorted(REFERENCE.parent.glob(f"{REFERENCE.stem}.*.json"))]
        assert kept, "no recording keeps the arrays' sums"
        far = [k for k in differ if not any(stats_close(array_stats(new_run[k]), r["stats"][k], 1e-9)
                                            for r in kept)]
        assert far == []
    else:
        assert differ == []
    # the runs did what they are for: the breach, the clamps, the battery, the sensors
    assert new_run["surface.x"][:, 2].min() < 0.1 < new_run["surface.x"][:, 2].max()
    assert np.any(np.abs(new_run["deep.b"][:, 3]) == 0.05)           # clamped at b_max
    assert new_run["deep.soc"][-1] > 0.0 and new_run["sim.ins.euler"].shape[0] > 100


@pytest.mark.skipif(not (Path(os.environ.get("AUV_REFERENCE_TREE", "/tmp/wt_head"))
                         / "plant_sim").is_dir(), reason="no checkout of the code before")
def test_arrays_equal_those_of_the_reference_checkout(new_run, tmp_path):
    old = _record(Path(os.environ.get("AUV_REFERENCE_TREE", "/tmp/wt_head")), tmp_path / "old.npz")
    assert set(old) == set(new_run)
    dev = {k: float(np.max(np.abs(old[k] - new_run[k]))) if old[k].size else 0.0 for k in old}
    assert all(old[k].tobytes() == new_run[k].tobytes() for k in old), dev


def test_state_is_fresh_arrays_of_the_state_vector(mares):
    cur = CurrentConfig(T=np.full(6, 60.0), B=np.array([0.5, 0.5, 0.2, 0, 0, 0]), b0=np.zeros(6),
                        b_max=np.full(6, 5.0), velocity_ned=np.array([0.1, 0.0, 0.0]))
    plant = Plant(mares, current=cur, seed=1)
    plant.reset(position=(1.0, 2.0, 3.0), euler=(0.1, 0.2, 0.3))
    for _ in range(50):
        plant.step(np.array([10.0, 12.0, -3.0, 2.0]))
    s1, s2 = plant.state, plant.state
    assert isinstance(s1, PlantState) and s1.kind == "truth" and s1 == s1
    x = plant.x
    assert np.array_equal(s1.position, x[0:3]) and np.array_equal(s1.quaternion, x[3:7])
    assert np.array_equal(s1.nu, x[7:13]) and np.array_equal(s1.thrust, x[13:])
    assert np.array_equal(s1.euler, quat_to_euler(x[3:7]))
    assert np.array_equal(s1.tau, applied_tau(x, np.array([10.0, 12.0, -3.0, 2.0]), plant._P))
    assert np.array_equal(s1.b, plant.current.b)
    s1.position[0] = 99.0                       # the holder's copy, not the plant's or another's
    s1.b[0] = 99.0
    assert s2.position[0] != 99.0 and plant.x[0] != 99.0
    assert plant.current.b[0] != 99.0 and plant.state.b[0] != 99.0
    # after a reset the state message is that of the new state, with no step taken
    plant.reset(position=(0.0, 0.0, 7.0))
    s = plant.state
    assert s.position.tolist() == [0.0, 0.0, 7.0] and s.euler.tolist() == [0.0, 0.0, 0.0]
    assert np.array_equal(s.tau, applied_tau(plant.x, np.zeros(4), plant._P))


def test_bare_rk4_step_and_derivative_keep_their_contract(mares):
    P = pack_params(mares, False)
    x = np.zeros(17)
    x[2], x[3] = 5.0, 1.0
    u = np.array([10.0, 10.0, 0.0, 0.0])
    dx = plant_deriv(x, u, np.zeros(6), np.zeros(3), P)
    assert dx[13] == pytest.approx(100.0) and dx[7] == 0.0       # lag: (10 - 0) / 0.1
    xn = rk4_step(x, 0.005, u, np.zeros(6), np.zeros(3), P)
    assert xn[7] > 0.0 and xn.shape == (17,) and x[7] == 0.0     # x is not changed
    with pytest.raises(ValueError, match="NaN or inf"):
        rk4_step(x, 0.005, np.array([np.nan, 0, 0, 0]), np.zeros(6), np.zeros(3), P)
    plant = Plant(mares)
    with pytest.raises(ValueError, match="NaN or inf"):
        plant.step(np.array([0.0, np.inf, 0.0, 0.0]))
    assert plant.t == 0.0 and plant.x[3] == 1.0                  # nothing was stepped


def test_gauss_markov_parameters_can_change_between_steps():
    """Assigning B or b_max recomputes the step's coefficients (and the block's sd * noise)."""
    a = GaussMarkov(np.full(3, 10.0), np.full(3, 0.5), np.random.default_rng(3))
    b = GaussMarkov(np.full(3, 10.0), np.full(3, 0.5), np.random.default_rng(3))
    for _ in range(20):
        a.step(0.01), b.step(0.01)
    a.B = np.full(3, 2.0)
    a.b_max = np.array([0.1, 0.1, 0.1])
    fresh = GaussMarkov(np.full(3, 10.0), np.full(3, 2.0), np.random.default_rng(0),
                        b0=b.b, b_max=np.array([0.1, 0.1, 0.1]))
    fresh._noise, fresh._i = b._noise, b._i                         # same draws from here
    for _ in range(40):
        assert np.array_equal(a.step(0.01), fresh.step(0.01))
    assert np.all(np.abs(a.b) <= 0.1) and np.any(np.abs(a.b) == 0.1)


def test_a_plant_step_is_fast(mares):
    """Generous bound (the machine is shared): the figures are in benchmarks/bench_plant.py."""
    cur = CurrentConfig(T=np.full(6, 60.0), B=np.array([0.5, 0.5, 0.2, 0, 0, 0]), b0=np.zeros(6),
                        b_max=np.full(6, 5.0), velocity_ned=np.array([0.1, 0.0, 0.0]))
    plant = Plant(mares, current=cur)
    plant.reset(position=(0.0, 0.0, 5.0))
    u = np.array([10.0, 12.0, 1.0, -1.0])
    plant.step(u)
    best = np.inf
    for _ in range(20):
        t0 = time.perf_counter()
        for _ in range(200):
            plant.step(u)
            plant.state
        best = min(best, (time.perf_counter() - t0) / 200)
    assert best < 250e-6                 # step + state; HEAD took ~180 us here, now ~15 us
