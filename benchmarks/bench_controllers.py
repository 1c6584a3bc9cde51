"""Controller benchmark: microseconds per step() of each controller (bare and inside
SafeController), per call of the guidance stages, LOS and allocation, and per control tick of
guidance + law + allocation; old code vs new in the same invocation, and the wall time of the
800 s full-space scenario (ch5_spiral) in-process. Target (issue 15): every controller step
<= 15 us, on this 2-core machine (where the issue measured 12-66 us).
Prints figures only.

    python benchmarks/bench_controllers.py                      # old = /tmp/wt_head if present
    python benchmarks/bench_controllers.py --old /path/to/old/checkout --quick
    python benchmarks/bench_controllers.py --cold     # + each law's first step in an empty numba cache

Each figure is the minimum over 5 repeats of CPU time per call of the measuring thread
(time.thread_time, with one BLAS thread: a spinning OpenBLAS worker, as scipy leaves one after
some calls, would count in the process's CPU time; see bench_observers.py): the machine is
shared, the minimum is the least disturbed. The old code runs in a subprocess
and so does the new (the two versions never share an interpreter): this file is run with
--json and the checkout first on sys.path, old and new alternating for --rounds rounds, and
each figure is the minimum over the rounds.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
os.environ["OPENBLAS_NUM_THREADS"] = "1"     # for the subprocesses too (numpy is loaded here)
DEFAULT_OLD = Path("/tmp/wt_head")
REPEATS = 5


def _best(fn, n: int) -> float:
    """us per call: min over REPEATS of the CPU time of n calls of fn(k)."""
    best = math.inf
    for _ in range(REPEATS):
        t0 = time.thread_time()
        for k in range(n):
            fn(k)
        best = min(best, time.thread_time() - t0)
    return best / n * 1e6


def measure(root: Path, n: int) -> dict[str, float]:
    """Every figure for the code under ``root`` (imported from there)."""
    sys.path.insert(0, str(root))
    from autopilot.allocation import PriorityAllocator, PseudoInverse
    from autopilot.control.backstepping import Backstepping, BacksteppingGains
    from autopilot.control.base import SafeController
    from autopilot.control.pch import PCHController, PCHGains
    from autopilot.control.underactuated import UnderactuatedGains, UnderactuatedPCH
    from autopilot.control.underactuated_bounded import BoundedUnderactuatedPCH
    from autopilot.guidance.guidance import HeadingFilter, LOSGuidance, Pacing
    from autopilot.guidance.los import LineOfSight
    from autopilot.guidance.mission import HoldGuidance, Leg, MissionGuidance
    from autopilot.guidance.trajectories import Helix, SpeedProfile
    from auv.vehicle.model import VehicleModel, load_vehicle
    import autopilot
    assert Path(autopilot.__file__).resolve().is_relative_to(root.resolve()), autopilot.__file__

    m = VehicleModel(load_vehicle(root / "configs" / "vehicles" / "mares.yaml"))
    traj = Helix((0, 0), 20.0, 2.0, 0.08, SpeedProfile(1.0, 60.0, 800.0))
    rng = np.random.default_rng(0)
    states = [(np.array([19.0, 2.0, 5.0, 0.02, -0.05, 1.7]) + 0.1 * rng.standard_normal(6),
               np.array([0.9, 0.05, 0.02, 0.01, 0.02, 0.05]) + 0.01 * rng.standard_normal(6))
              for _ in range(64)]
    refs = [traj(100.0 + 0.02 * k) for k in range(64)]
    Q6, DA = np.array([40.0, 40, 40, 20, 60, 60]), np.array([40.0, 60, 60, 0.5, 20, 20])
    DU = np.array([5.0, 0, 40, 0, 30, 30])

    def ctrls():
        return {
            "PCH stage 1 (literal, eq 4.44)": PCHController(m, PCHGains(Q6, DA)),
            "PCH stage 1 (tracking)": PCHController(m, PCHGains(Q6, DA, form="tracking")),
            "PCH + L2 (stage 2)": PCHController(m, PCHGains(Q6, DA, form="tracking", gamma=0.2)),
            "PCH + adaptive L2 (stage 3)": PCHController(m, PCHGains(Q6, DA, form="tracking", gamma=0.2,
                                                                   adaptive_Q=np.ones(6))),
            "underactuated PCH + LOS (eq 5.15)": UnderactuatedPCH(m, UnderactuatedGains(5.0, 50.0, DU)),
            "underactuated PCH, bounded form": BoundedUnderactuatedPCH(m, UnderactuatedGains(5.0, 50.0, DU)),
            "backstepping (3 alpha evals)": Backstepping(m, BacksteppingGains(
                5.0, np.array([500.0, 1000, 1000]), np.array([10.0, 10]), np.array([-0.2, 0, 0]))),
        }

    out: dict[str, float] = {}
    for safe in (False, True):
        for name, c in ctrls().items():
            c = SafeController(c) if safe else c

            def f(k, c=c):
                c.step(100.0 + 0.02 * k, *states[k % 64], refs[k % 64], 0.02)
            for k in range(50):
                f(k)                                    # warm-up (and the compiled kernel)
            out[("safe: " if safe else "") + name] = _best(f, n)

    etas = [np.concatenate([refs[k].eta[:3] + 0.3 * rng.standard_normal(3), states[k][0][3:]])
            for k in range(64)]
    helix_los = LOSGuidance(traj, LineOfSight(3.0, 0.5), Pacing(), HeadingFilter(1.0))
    plain_los = LOSGuidance(traj, LineOfSight(3.0, 0.5))
    legs = [Leg(np.array([200.0, 0.0, 8.0]), 1.0, 0.0, 0), Leg(np.array([200.0, 100.0, 8.0]), 1.0, 0.0, 1)]
    mission = MissionGuidance(legs, np.zeros(3), LineOfSight(3.0, 0.5), pacing=Pacing(),
                              heading_filter=HeadingFilter(1.0))
    hold = HoldGuidance(np.array([5.0, 3.0, 8.0]))
    los = LineOfSight(3.0, 0.5)
    thr = m.params.thrusters
    prio = PriorityAllocator(thr, [0, 2, 4, 5])
    pinv = PseudoInverse(thr)
    taus = [np.array([20.0, 0.0, 15.0, 0.0, 3.0, 4.0]) * (1 + 0.1 * rng.standard_normal(6)) for _ in range(64)]
    big = [t * 8 for t in taus]                               # saturating: the priority scaling runs
    mission_eta = [np.array([0.02 * k % 150, 0.3, 8.0, 0.01, 0.0, 0.05]) for k in range(64)]
    cases = {
        "trajectory: Helix(t)": lambda k: traj(100.0 + 0.02 * k),
        "LOS angles (eqs 5.1-5.2)": lambda k: los(etas[k % 64][:3], refs[k % 64].eta[:3], refs[k % 64].eta_dot[:3], 1.7),
        "guidance: LOS + path clock + filter (bounded form)": lambda k: helix_los(100.0 + 0.02 * k, etas[k % 64]),
        "guidance: LOS (thesis form)": lambda k: plain_los(100.0 + 0.02 * k, etas[k % 64]),
        "guidance: mission leg (carrot, LOS, clock, filter)": lambda k: mission(0.02 * k, mission_eta[k % 64]),
        "guidance: station keeping": lambda k: hold(0.02 * k, etas[k % 64]),
        "allocation: priority, in limits": lambda k: prio(taus[k % 64]),
        "allocation: priority, saturating": lambda k: prio(big[k % 64]),
        "allocation: pseudo-inverse": lambda k: pinv(taus[k % 64]),
        "thruster saturation": lambda k: thr.saturate(big[k % 64][:4]),
    }
    law = SafeController(BoundedUnderactuatedPCH(m, UnderactuatedGains(5.0, 50.0, DU)))
    tick_los = LOSGuidance(traj, LineOfSight(3.0, 0.5), Pacing(), HeadingFilter(1.0))

    def tick(k):
        t = 100.0 + 0.02 * k
        _, desired = tick_los(t, etas[k % 64])
        o = law.step(t, etas[k % 64], states[k % 64][1], desired, 0.02)
        f = prio(o.tau)
        law.applied(thr.B_T @ thr.saturate(f))
    cases["tick: guidance + bounded law (safe) + allocation"] = tick
    for name, fn in cases.items():
        for k in range(20):
            fn(k)
        out[name] = _best(fn, n)
    return out


COLD = """
import sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from auv.vehicle.model import VehicleModel, load_vehicle
from autopilot.control.backstepping import Backstepping, BacksteppingGains
from autopilot.control.pch import PCHController, PCHGains
from autopilot.control.underactuated import UnderactuatedGains
from autopilot.control.underactuated_bounded import BoundedUnderactuatedPCH
from autopilot.guidance.trajectories import Helix, SpeedProfile
m = VehicleModel(load_vehicle(sys.argv[1] + "/configs/vehicles/mares.yaml"))
r = Helix((0, 0), 20.0, 2.0, 0.08, SpeedProfile(1.0, 60.0, 800.0))(100.0)
eta, nu = np.array([19.0, 2.0, 5.0, 0.02, -0.05, 1.7]), np.array([0.9, 0.05, 0.02, 0.01, 0.02, 0.05])
laws = [BoundedUnderactuatedPCH(m, UnderactuatedGains(5.0, 50.0, np.array([5.0, 0, 40, 0, 30, 30]))),
        PCHController(m, PCHGains(np.ones(6), np.ones(6), form="tracking", gamma=0.2, adaptive_Q=np.ones(6))),
        Backstepping(m, BacksteppingGains(5.0, np.array([500.0, 1000, 1000]), np.array([10.0, 10]),
                                          np.array([-0.2, 0, 0])))]
out = []
for c in laws:
    t0 = time.process_time()
    c.step(100.0, eta, nu, r, 0.02)
    out.append(time.process_time() - t0)
print(" ".join(f"{v:.2f}" for v in out))
"""


def cold(root: Path) -> list[float] | None:
    """CPU s of the first step of the bounded law, then PCH stage 3, then backstepping, in a
    fresh process with an empty numba cache (the vehicle model built first)."""
    import os
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run([sys.executable, "-c", COLD, str(root)], capture_output=True, text=True,
                           cwd=str(root), env={**os.environ, "NUMBA_CACHE_DIR": d})
    return [float(v) for v in r.stdout.split()] if r.returncode == 0 else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", type=Path, default=DEFAULT_OLD, help="checkout of the old code (default %(default)s)")
    ap.add_argument("--n", type=int, default=2000, help="calls per repeat")
    ap.add_argument("--rounds", type=int, default=3, help="old / new alternations (min over them)")
    ap.add_argument("--quick", action="store_true", help="skip the 800 s ch5_spiral run")
    ap.add_argument("--cold", action="store_true", help="also the first step's compile in an empty numba cache")
    ap.add_argument("--json", type=Path, help=argparse.SUPPRESS)    # the subprocess: measure this root
    a = ap.parse_args()
    if a.json is not None:
        print(json.dumps(measure(a.json, a.n)))
        return
    # old and new alternate, each in its own subprocess, and each figure is the minimum over
    # the rounds: the load of a shared machine changes by the minute
    roots = [("new", ROOT)] + ([("old", a.old)] if a.old.is_dir() else [])
    best: dict[str, dict[str, float]] = {}
    for k in range(a.rounds):
        for label, root in (roots if k % 2 == 0 else roots[::-1]):
            r = subprocess.run([sys.executable, __file__, "--json", str(root), "--n", str(a.n)],
                               capture_output=True, text=True, cwd=str(root))
            if r.returncode != 0:
                print(f"{label} code at {root} failed:\n{r.stderr[-2000:]}")
                continue
            got = json.loads(r.stdout.strip().splitlines()[-1])
            mine = best.setdefault(label, {})
            for name, v in got.items():
                mine[name] = min(v, mine.get(name, math.inf))
    new, old = best["new"], best.get("old")
    from rich.console import Console
    from rich.table import Table
    con = Console(width=120)
    t = Table(title=f"us per call (CPU, min of {a.rounds} rounds x {REPEATS} x {a.n}); old: {a.old if old else 'n/a'}")
    for col in ("", "old", "new", "old / new"):
        t.add_column(col, justify="right" if col else "left")
    for name, v in new.items():
        o = None if old is None else old.get(name)
        t.add_row(name, "" if o is None else f"{o:.1f}", f"{v:.1f}", "" if o is None else f"{o / v:.1f}x")
    con.print(t)
    if a.cold:
        names = ("bounded law", "PCH stage 3", "backstepping")
        for label, root in (("old", a.old), ("new", ROOT)):
            v = cold(root) if root.is_dir() else None
            con.print(f"first step, empty numba cache ({label}): " + (
                ", ".join(f"{n} {x:.2f} s CPU" for n, x in zip(names, v)) if v else "n/a"))
    if a.quick:
        return
    sys.path.insert(0, str(ROOT))
    from auv.batch.closed_loop import run_closed_loop
    from auv.scenario import load_scenario
    sc = load_scenario(ROOT / "configs" / "scenarios" / "ch5_spiral.yaml")
    run_closed_loop(sc, duration=2.0)                    # warm-up
    t0, c0 = time.perf_counter(), time.process_time()
    res = run_closed_loop(sc)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    con.print(f"ch5_spiral (new code): {sc.duration:.0f} s simulated (200 Hz plant, 50 Hz controller, 4 thrusters) "
              f"in {wall:.1f} s wall, {cpu:.1f} s CPU (loop {res.sim.wall_time_s:.1f} s), "
              f"{sc.duration / wall:.0f}x real time")


if __name__ == "__main__":
    main()
