"""The plant kernel on a cold numba cache (auv/jit.py): the interpreted kernel gives
the compiled kernel's rows bit for bit, and a cold start steps at once while a child process
compiles, switches to the compiled kernel, and leaves the cache written and no child behind.
The timings are printed by benchmarks/bench_cold_start.py; here only their order is asserted
(the first step comes before the compile is done)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
RECORDER = ROOT / "tests" / "plant_record.py"
N_STEPS = 600                 # the surface case reaches the surface band (z < d / 2) by then
# s between the interpreted calls while a child compiles: flat out they took a core for as long
# as the compile, for nothing the test asserts (the calls go on, and the rows are compared)
PACE_S = "0.05"


def _record(tmp: Path, mode: str) -> dict[str, np.ndarray]:
    out = tmp / f"{mode}.npz"
    subprocess.run([sys.executable, str(RECORDER), str(ROOT), str(out), str(N_STEPS)], check=True,
                   timeout=600, cwd=str(ROOT), env={**os.environ, "AUV_JIT": mode})
    with np.load(out) as d:
        return {k: d[k] for k in d.files}


def test_the_interpreted_kernel_gives_the_compiled_rows_bit_for_bit(tmp_path):
    """Every run of the plant's recorder (deep with a clamped current bias and the battery,
    breaching and floating, no thruster lag, the ideal actuator, a thruster failure and a
    current change, simulate() with the sensors): the same arrays, bit for bit."""
    compiled, interpreted = _record(tmp_path, "wait"), _record(tmp_path, "python")
    assert set(compiled) == set(interpreted) and len(compiled) > 40
    differ = [k for k in compiled if not np.array_equal(compiled[k], interpreted[k], equal_nan=True)]
    assert differ == []
    assert interpreted["surface.x"][:, 2].min() < 0.05             # the surface form of eq 2.15 ran


COLD = r"""
import json, sys, time
import numpy as np
from plant_sim import CurrentConfig, Plant
from plant_sim.integrator import plant_kernel
from auv.vehicle.model import VehicleModel, load_vehicle
cur = CurrentConfig(T=np.full(6, 60.0), B=np.array([0.5, 0.5, 0.25, 0.02, 0.0, 0.01]),
                    b0=np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0]), b_max=np.full(6, 5.0),
                    velocity_ned=np.array([0.1, 0.05, 0.0]))
p = Plant(VehicleModel(load_vehicle(sys.argv[1] + "/configs/vehicles/mares.yaml")), current=cur, seed=3)
p.reset(position=(0.0, 0.0, 0.4))
rng = np.random.default_rng(1)
X, child_busy, k = [], [], 0
n_after = int(sys.argv[2])
pace = float(sys.argv[4]) if len(sys.argv) > 4 else 0.0
while True:
    u = rng.normal(0.0, 20.0, 4)
    Y = p.advance(u, 4)
    X.append(Y[:, :p.x.size].copy())
    if k <= 1:                     # its child starts at the second call (auv/jit.py's queue)
        child_busy.append(plant_kernel._child is not None and plant_kernel._child.poll() is None)
    k += 1
    if plant_kernel.fast is not None:
        n_after -= 1
        if n_after < 0:
            break
    elif k > 200000:
        break
    elif pace:
        time.sleep(pace)           # the other test workers have the cores while the child compiles
np.save(sys.argv[3], np.concatenate(X))
print(json.dumps({"calls": k, "switched": plant_kernel.fast is not None,
                  "child_busy_at_second_step": child_busy[1],
                  "child_pid": plant_kernel._child.pid if plant_kernel._child else None,
                  "switched_after_s": plant_kernel.switched_at}))
"""


@pytest.fixture
def cold_cache(tmp_path):
    d = tmp_path / "numba_cache"
    d.mkdir()
    return d


def test_a_cold_start_steps_at_once_and_switches_to_the_compiled_kernel(tmp_path, cold_cache):
    """Empty NUMBA_CACHE_DIR: the first advances return while the child still compiles (it
    starts at the second); the compiled kernel takes over; the rows across the switch are those of a run with the
    compiled kernel from the start; the cache is written; the child is gone at exit."""
    import psutil
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cold_cache)}
    r = subprocess.run([sys.executable, "-c", COLD, str(ROOT), "50", str(tmp_path / "bg.npy"), PACE_S],
                       env={**env, "AUV_JIT": "background"}, capture_output=True, text=True,
                       timeout=600, cwd=str(ROOT))
    assert r.returncode == 0, r.stderr[-3000:]
    bg = json.loads(r.stdout.strip().splitlines()[-1])
    assert bg["child_busy_at_second_step"] and bg["switched"] and bg["switched_after_s"] > 0
    assert bg["calls"] > 51                         # interpreted steps, then 51 compiled calls
    assert not psutil.pid_exists(bg["child_pid"]) or \
        psutil.Process(bg["child_pid"]).status() == psutil.STATUS_ZOMBIE
    assert any(cold_cache.rglob("*.nbi")) and any(cold_cache.rglob("*.nbc"))
    # the same run, compiled from the first call (the cache is warm now): the same rows
    r = subprocess.run([sys.executable, "-c", COLD, str(ROOT), str(bg["calls"] - 1),
                        str(tmp_path / "warm.npy")], env={**env, "AUV_JIT": "wait"},
                       capture_output=True, text=True, timeout=600, cwd=str(ROOT))
    assert r.returncode == 0, r.stderr[-3000:]
    warm = json.loads(r.stdout.strip().splitlines()[-1])
    assert warm["calls"] == bg["calls"] and warm["child_pid"] is None
    assert np.array_equal(np.load(tmp_path / "bg.npy"), np.load(tmp_path / "warm.npy"))
    # the warm step on this cache (the plant kernel in it now) compiles the INS sample's too
    assert not any(cold_cache.rglob("ins_kernel*.nbi"))
    r = subprocess.run([sys.executable, "-m", "auv.batch.warm", "--part", "plant"], env=env,
                       capture_output=True, text=True, timeout=600, cwd=str(ROOT))
    assert r.returncode == 0, r.stderr[-3000:]
    assert any(cold_cache.rglob("ins_kernel*.nbi")) and any(cold_cache.rglob("ins_kernel*.nbc"))


def test_a_bad_mode_is_a_clear_error(monkeypatch):
    from auv import jit
    monkeypatch.setenv("AUV_JIT", "sometimes")
    with pytest.raises(ValueError, match="AUV_JIT must be one of background, wait, python"):
        jit.mode()


QUEUE = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from autopilot.observers.lyapunov import LyapunovGains, LyapunovObserver
from autopilot.observers.pch import PCHObserver, PCHObserverGains
from autopilot.observers.predict import lyapunov_advance, pch_advance
from auv.vehicle.messages import InsSample
from auv.vehicle.model import VehicleModel, load_vehicle
m = VehicleModel(load_vehicle(sys.argv[1] + "/configs/vehicles/mares.yaml"))
eta0, nu0 = np.array([0.0, 0, 5, 0.05, 0.02, 0.3]), np.array([1.0, 0.05, 0, 0, 0, 0.01])
obs = [PCHObserver(m, PCHObserverGains(), eta0, nu0), LyapunovObserver(m, LyapunovGains(), eta0, nu0)]
kernels = (pch_advance, lyapunov_advance)
tau = np.array([4.0, 0, 1.0, 0, 0.2, 0.1])
rows, most_children, t, k, t0 = [], 0, 0.0, 0, time.monotonic()
n = int(sys.argv[2])
while (k < n if n else any(kn.fast is None for kn in kernels)) and time.monotonic() - t0 < 300:
    t += 0.02
    k += 1
    s = [InsSample(t, t, np.array([0.0, 0.01, 0.3]), np.zeros(3), np.array([1.0, 0, 0]), np.zeros(3))]
    for o in obs:
        e = o.update(t, s, tau)
        rows.append(np.r_[e.eta, e.nu])
    most_children = max(most_children, sum(kn._child is not None and kn._child.poll() is None for kn in kernels))
    if not n:
        time.sleep(float(sys.argv[4]))   # the other test workers have the cores while the children compile
np.save(sys.argv[3], np.array(rows))
print(json.dumps({"ticks": k, "switched": [kn.fast is not None for kn in kernels],
                  "started": [kn._child is not None for kn in kernels], "most_children": most_children}))
"""


def test_kernels_on_a_cold_cache_compile_one_at_a_time(tmp_path, cold_cache):
    """Two kernels first called in the same tick on an empty cache (the PCH and Lyapunov
    observers' predictions): one compile child at a time, both switch to their compiled
    kernel, and the estimates across both switches are those of the interpreted kernels."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cold_cache)}
    r = subprocess.run([sys.executable, "-c", QUEUE, str(ROOT), "0", str(tmp_path / "bg.npy"), PACE_S],
                       env={**env, "AUV_JIT": "background"}, capture_output=True, text=True,
                       timeout=600, cwd=str(ROOT))
    assert r.returncode == 0, r.stderr[-3000:]
    bg = json.loads(r.stdout.strip().splitlines()[-1])
    assert bg["switched"] == [True, True] and bg["started"] == [True, True] and bg["most_children"] == 1
    r = subprocess.run([sys.executable, "-c", QUEUE, str(ROOT), str(bg["ticks"]), str(tmp_path / "py.npy")],
                       env={**env, "AUV_JIT": "python"}, capture_output=True, text=True, timeout=600,
                       cwd=str(ROOT))
    assert r.returncode == 0, r.stderr[-3000:]
    assert np.array_equal(np.load(tmp_path / "bg.npy"), np.load(tmp_path / "py.npy"))


def test_the_warm_step_refuses_an_unknown_part_and_shares_the_parts_over_its_jobs(capsys):
    from auv.batch import warm
    with pytest.raises(ValueError, match="unknown part"):
        warm.compile_kernels(parts=("plant", "sonar"))
    with pytest.raises(SystemExit):
        warm.main(["--jobs", "0"])
    assert "--jobs must be >= 1" in capsys.readouterr().err
    # the split whose longest job is shortest: the plant's, the EKF's and the Lyapunov
    # observer's kernels (13.0 s) beside the PCH observers', the laws' and backstepping's (12.9)
    jobs = warm.share(warm.PARTS, 2)
    assert jobs == [["plant", "ekf", "lyapunov"], ["observers", "laws", "backstepping"]]
    assert max(sum(warm.COLD_S[q] for q in j) for j in jobs) < 0.51 * sum(warm.COLD_S.values())
    assert sorted(q for j in warm.share(warm.PARTS, 3) for q in j) == sorted(warm.PARTS)
    assert sorted(warm.share(warm.PARTS, 8)) == sorted([q] for q in warm.PARTS)   # one each
    assert warm.share(("ekf",), 2) == [["ekf"]]
    assert warm.share(("laws", "plant"), 2) == [["laws"], ["plant"]]
    assert warm.main(["--jobs", "2"]) == 0                         # the cache is warm here
    assert "kernels ready" in capsys.readouterr().out


PROBE = r"""
import json, sys, time
import numpy as np
t0 = time.process_time()
from plant_sim import Plant
from auv.vehicle.model import VehicleModel, load_vehicle
p = Plant(VehicleModel(load_vehicle(sys.argv[1] + "/configs/vehicles/mares.yaml")))
p.reset()
p.step(np.zeros(p.n_u))                        # the first kernel load: numba's target set up
from numba.np import arraymath
first = {"scipy_linalg_in": "scipy.linalg" in sys.modules, "have_blas": arraymath._HAVE_BLAS,
         "cpu_s": time.process_time() - t0}
from scipy.linalg import expm                   # a later import of the package as usual
import scipy.linalg.cython_blas as cb
print(json.dumps({**first, "e": float(expm(np.eye(1))[0, 0]),
                  "same_module": cb is sys.modules["scipy.linalg.cython_blas"],
                  "capi": len(cb.__pyx_capi__)}))
"""


def test_numbas_blas_probe_does_not_import_scipy_linalg_and_a_later_import_works():
    """The first kernel load sets up numba's CPU target, whose BLAS probe found the preloaded
    cython_blas: scipy.linalg is not imported, numba has BLAS; importing scipy.linalg after
    that works and uses the same extension module."""
    import math
    r = subprocess.run([sys.executable, "-c", PROBE, str(ROOT)], capture_output=True, text=True,
                       timeout=120, cwd=str(ROOT))
    assert r.returncode == 0, r.stderr[-3000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert not got["scipy_linalg_in"] and got["have_blas"]
    assert got["e"] == pytest.approx(math.e) and got["same_module"] and got["capi"] > 100


LOAD = r"""
import json, sys
import numpy as np
from plant_sim import Plant
from plant_sim.integrator import plant_kernel
from auv.vehicle.model import VehicleModel, load_vehicle
p = Plant(VehicleModel(load_vehicle(sys.argv[1] + "/configs/vehicles/mares.yaml")))
p.reset(position=(1.0, -2.0, 3.0), euler=(0.1, -0.05, 0.7), nu=(1.0, 0.1, -0.1, 0.02, 0.0, 0.05))
for _ in range(20):
    p.step(np.array([20.0, 15.0, -3.0, 4.0]))
out = {"x": p.x.tolist(), "compiled": plant_kernel.fast is not None,
       "hits": sum(plant_kernel.disp.stats.cache_hits.values()),
       "refreshed": "numba.np.polynomial.polynomial_core" in sys.modules}
from numba import njit                          # a compile after that: numba refreshes as usual
out["compiled_later"] = float(njit(lambda a: np.sum(a * 2.0))(np.arange(4.0)))
out["refreshed_later"] = "numba.np.polynomial.polynomial_core" in sys.modules
print(json.dumps(out))
"""


def test_a_cached_kernel_loads_without_numbas_refresh_and_steps_as_the_python_kernel():
    """The first call loads the plant's kernel from the (warm) cache without numba's
    registry refresh (none of the modules only it imports is in), and 20 steps give the
    interpreted kernel's state bit for bit; a later compile in the same process still works."""
    def run(jit: str) -> dict:
        r = subprocess.run([sys.executable, "-c", LOAD, str(ROOT)], capture_output=True, text=True,
                           timeout=120, cwd=str(ROOT), env={**os.environ, "AUV_JIT": jit})
        assert r.returncode == 0, r.stderr[-3000:]
        return json.loads(r.stdout.strip().splitlines()[-1])
    fast, slow = run("background"), run("python")
    assert fast["compiled"] and fast["hits"] == 1 and not fast["refreshed"]
    assert not slow["compiled"]
    assert fast["x"] == slow["x"]
    assert fast["compiled_later"] == 12.0 and fast["refreshed_later"]
