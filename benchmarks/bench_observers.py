"""Observer benchmark: microseconds per update() (one 50 Hz step with an INS sample, a depth
sample every 5th step and a beacon fix every 50th) for each observer. Target (issue 4):
<= 100 us per update. Prints figures only.
    python benchmarks/bench_observers.py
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

from autopilot.observers.ekf import EKF, EKFGains  # noqa: E402
from autopilot.observers.fused import FusedGains, FusedObserver  # noqa: E402
from autopilot.observers.lyapunov import LyapunovGains, LyapunovObserver  # noqa: E402
from autopilot.observers.pch import PCHObserver, PCHObserverGains  # noqa: E402
from vehicle.messages import BeaconFix, DepthSample, InsSample  # noqa: E402
from vehicle.model import VehicleModel, load_vehicle  # noqa: E402


def bench(make, n=3000) -> float:
    warm = make()                                   # JIT compile / cache load outside the timing
    for k in range(1, 20):
        warm.update(0.02 * k, [], np.zeros(6))
    obs = make()
    tau = np.array([4.0, 0, 0, 0, 0, 0.1])
    t, total = 0.0, 0.0
    for k in range(n):
        t += 0.02
        s = [InsSample(t, t, np.array([0.0, 0.0, 0.02 * t]), np.array([0, 0, 0.02]), np.array([1.0, 0, 0]),
                       np.array([t, 0.0, 5.0]))]
        if k % 5 == 0:
            s.append(DepthSample(t, t, 5.0))
        if k % 50 == 0:
            s.append(BeaconFix(t - 0.3, t, np.array([t, 0.0, 5.0]), 0.3))
        t0 = time.perf_counter()
        obs.update(t, s, tau)
        total += time.perf_counter() - t0
    return total / n * 1e6


def main() -> None:
    m = VehicleModel(load_vehicle(ROOT / "configs" / "vehicles" / "mares.yaml"))
    eta0 = np.array([0.0, 0, 5, 0, 0, 0])
    nu0 = np.array([1.0, 0, 0, 0, 0, 0])
    makers = {
        "PCH (INS + depth)": lambda: PCHObserver(m, PCHObserverGains(), eta0, nu0),
        "fused (PCH + INS DR + body-frame drift KF, 4 states)":
            lambda: FusedObserver(PCHObserver(m, PCHObserverGains(), eta0, nu0)),
        "fused, old form (model DR, NED drift)":
            lambda: FusedObserver(PCHObserver(m, PCHObserverGains(), eta0, nu0),
                                  FusedGains(dead_reckoning="model", drift_frame="ned")),
        "Lyapunov (fixes + attitude)": lambda: LyapunovObserver(m, LyapunovGains(), eta0, nu0),
        "EKF (18 states: + INS attitude / velocity bias; numerical Jacobian)":
            lambda: EKF(m, EKFGains(), eta0, nu0),
    }
    t = Table(title="observer update() at 50 Hz (median of 3 runs)")
    t.add_column("observer")
    t.add_column("us/update", justify="right")
    for name, mk in makers.items():
        t.add_row(name, f"{sorted(bench(mk) for _ in range(3))[1]:.0f}")
    Console(width=110).print(t)


if __name__ == "__main__":
    main()
