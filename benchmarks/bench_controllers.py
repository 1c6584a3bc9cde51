"""Controller benchmark: microseconds per step() of each controller, and the wall time of the
800 s full-space scenario (ch5_spiral) in-process. Targets (issue 3): <= 100 us per step;
800 s simulated in <= 20 s wall. Prints figures only.
    python benchmarks/bench_controllers.py
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from autopilot.control.backstepping import Backstepping, BacksteppingGains  # noqa: E402
from autopilot.control.base import SafeController  # noqa: E402
from autopilot.control.pch import PCHController, PCHGains  # noqa: E402
from autopilot.control.underactuated import UnderactuatedGains, UnderactuatedPCH  # noqa: E402
from autopilot.control.underactuated_bounded import BoundedUnderactuatedPCH  # noqa: E402
from autopilot.guidance import Helix, SpeedProfile  # noqa: E402
from batch.closed_loop import run_closed_loop  # noqa: E402
from batch.scenario import load_scenario  # noqa: E402
from vehicle.model import VehicleModel, load_vehicle  # noqa: E402


def per_step(ctrl, traj, n=5000) -> float:
    rng = np.random.default_rng(0)
    states = [(np.array([19.0, 2.0, 5.0, 0.02, -0.05, 1.7]) + 0.1 * rng.standard_normal(6),
               np.array([0.9, 0.05, 0.02, 0.01, 0.02, 0.05]) + 0.01 * rng.standard_normal(6))
              for _ in range(64)]
    refs = [traj(100.0 + 0.02 * k) for k in range(64)]
    for k in range(50):
        ctrl.step(100.0, *states[k % 64], refs[k % 64], 0.02)
    t0 = time.perf_counter()
    for k in range(n):
        ctrl.step(100.0 + 0.02 * k, *states[k % 64], refs[k % 64], 0.02)
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    m = VehicleModel(load_vehicle(ROOT / "configs" / "vehicles" / "mares.yaml"))
    traj = Helix((0, 0), 20.0, 2.0, 0.08, SpeedProfile(1.0, 60.0, 800.0))
    Q6, DA = np.array([40.0, 40, 40, 20, 60, 60]), np.array([40.0, 60, 60, 0.5, 20, 20])
    ctrls = {
        "PCH stage 1 (literal, eq 4.44)": PCHController(m, PCHGains(Q6, DA)),
        "PCH stage 1 (tracking)": PCHController(m, PCHGains(Q6, DA, form="tracking")),
        "PCH + L2 (stage 2)": PCHController(m, PCHGains(Q6, DA, form="tracking", gamma=0.2)),
        "PCH + adaptive L2 (stage 3)": PCHController(m, PCHGains(Q6, DA, form="tracking", gamma=0.2,
                                                               adaptive_Q=np.ones(6))),
        "underactuated PCH + LOS": UnderactuatedPCH(m, UnderactuatedGains(5.0, 50.0, np.array([5.0, 0, 40, 0, 30, 30]))),
        "underactuated PCH, bounded form": BoundedUnderactuatedPCH(
            m, UnderactuatedGains(5.0, 50.0, np.array([5.0, 0, 40, 0, 30, 30]))),
        "backstepping (3 alpha evals)": Backstepping(m, BacksteppingGains(5.0, np.array([500.0, 1000, 1000]),
                                                                       np.array([10.0, 10]), np.array([-0.2, 0, 0]))),
    }
    con = Console(width=120)
    t = Table(title="controller step()")
    t.add_column("controller")
    t.add_column("us/step", justify="right")
    t.add_column("us/step with SafeController", justify="right")
    for name, c in ctrls.items():
        t.add_row(name, f"{per_step(c, traj):.1f}", f"{per_step(SafeController(c), traj):.1f}")
    con.print(t)
    sc = load_scenario(ROOT / "configs" / "scenarios" / "ch5_spiral.yaml")
    run_closed_loop(sc, duration=2.0)                    # warm-up
    t0 = time.perf_counter()
    res = run_closed_loop(sc)
    wall = time.perf_counter() - t0
    con.print(f"ch5_spiral: {sc.duration:.0f} s simulated (200 Hz plant, 50 Hz controller, 4 thrusters) "
              f"in {wall:.1f} s wall (loop {res.sim.wall_time_s:.1f} s), {sc.duration / wall:.0f}x real time")


if __name__ == "__main__":
    main()
