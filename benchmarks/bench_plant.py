"""Plant benchmark: microseconds per RK4 step and the real-time factor of 800 s simulated.

Target (issue 2): <= 30 us per step, i.e. >= 150x real time at 200 Hz. Prints figures only.
    python benchmarks/bench_plant.py [--seconds 800]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from plant_sim import CurrentConfig, Plant, simulate  # noqa: E402
from sensors import build_sensors, load_sensor_config  # noqa: E402
from vehicle.model import VehicleModel, load_vehicle  # noqa: E402


def per_step(plant: Plant, u: np.ndarray, n: int = 20000) -> float:
    plant.step(u)                                   # warm (JIT already compiled or cached)
    t0 = time.perf_counter()
    for _ in range(n):
        plant.step(u)
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=800.0)
    args = ap.parse_args()
    model = VehicleModel(load_vehicle(ROOT / "configs" / "vehicles" / "mares.yaml"))
    cur = CurrentConfig(T=np.full(6, 60.0), B=np.array([0.5, 0.5, 0.2, 0, 0, 0]), b0=np.zeros(6),
                        b_max=np.full(6, 5.0), velocity_ned=np.array([0.1, 0.05, 0.0]))
    t_jit = time.perf_counter()
    Plant(model).step(np.zeros(4))
    t_jit = time.perf_counter() - t_jit
    rows = []
    rows.append(("RK4 step, 4 thrusters + lag", per_step(Plant(model), np.array([10.0, 12, 1, -1]))))
    rows.append(("RK4 step, thrusters + current", per_step(Plant(model, current=cur), np.array([10.0, 12, 1, -1]))))
    rows.append(("RK4 step, ideal 6-DOF", per_step(Plant(model, actuator="ideal"), np.array([5.0, 0, 0, 0, 0, 0.1]))))
    con = Console(width=160)
    t = Table(title="plant step (dt = 5 ms)")
    t.add_column("case")
    t.add_column("us/step", justify="right")
    t.add_column("x real time @200 Hz", justify="right")
    for name, us in rows:
        t.add_row(name, f"{us:.1f}", f"{5000.0 / us:.0f}")
    con.print(t)
    sens = build_sensors(load_sensor_config(ROOT / "configs" / "sensors" / "default.yaml"), 1)
    for label, sensors in (("no sensors", {}), ("INS+depth+beacon", sens)):
        plant = Plant(model, current=cur)
        plant.reset(position=(0, 0, 5))
        res = simulate(plant, args.seconds, np.array([10.0, 10, 0, 0]), sensors)
        con.print(f"simulate {args.seconds:.0f} s ({label}): wall {res.wall_time_s:.2f} s, "
                  f"real-time factor {args.seconds / res.wall_time_s:.0f}x")
    con.print(f"first-call JIT/cache load: {t_jit:.2f} s")


if __name__ == "__main__":
    main()
