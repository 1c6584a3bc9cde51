"""Records a seeded plant / simulate run with the code found on ``sys.argv[1]`` (a checkout)
into the npz ``sys.argv[2]``: used by tests/test_plant_speed.py to compare a copy of the code
before a change with the code after it, bit for bit, each in its own process."""
from __future__ import annotations

import sys

ROOT = sys.argv[1]
sys.path.insert(0, ROOT)

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from plant_sim import CurrentConfig, Plant, simulate  # noqa: E402
from sensors import build_sensors, load_sensor_config  # noqa: E402
if (Path(ROOT) / "vehicle").is_dir():                  # the layout before 8506003 (625a81c)
    from vehicle.model import VehicleModel, load_vehicle  # noqa: E402
    from vehicle.processes import GaussMarkov  # noqa: E402
else:
    from auv.vehicle.model import VehicleModel, load_vehicle  # noqa: E402
    from auv.vehicle.processes import GaussMarkov  # noqa: E402

N = int(sys.argv[3]) if len(sys.argv) > 3 else 3000


def _vehicle(overrides=None) -> VehicleModel:
    return VehicleModel(load_vehicle(Path(ROOT) / "configs" / "vehicles" / "mares.yaml", overrides))


def _steps(plant: Plant, u_of_k, n: int) -> dict[str, np.ndarray]:
    """n steps; after each step the state, the bias and the truth message as sensors see it."""
    rows: dict[str, list] = {k: [] for k in ("x", "b", "euler", "tau", "thrust", "soc", "power")}
    for k in range(n):
        plant.step(u_of_k(k))
        s = plant.state
        rows["x"].append(plant.x.copy())
        rows["b"].append(plant.current.b.copy())
        rows["euler"].append(s.euler)
        rows["tau"].append(s.tau)
        rows["thrust"].append(s.thrust)
        bat = plant.battery
        rows["soc"].append(bat.consumed_ah if bat is not None else 0.0)
        rows["power"].append(bat.power if bat is not None else 0.0)
    return {k: np.array(v) for k, v in rows.items()}


def main() -> None:
    out: dict[str, np.ndarray] = {}
    cur = CurrentConfig(T=np.full(6, 60.0), B=np.array([0.5, 0.5, 0.25, 0.02, 0.0, 0.01]),
                        b0=np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0]),
                        b_max=np.array([6, 6, 3, 0.05, 0, 0.05]), velocity_ned=np.array([0.1, 0.05, 0.0]))
    rng = np.random.default_rng(42)
    U = rng.normal(0.0, 15.0, (N, 4))
    cases = {
        # deep, thrusters with lag, current with bias and clamps, battery
        "deep": (Plant(_vehicle(), current=cur, seed=5), (0.0, 0.0, 8.0), lambda k: U[k]),
        # released just under the surface with upward thrust: breaches, floats, dives back
        "surface": (Plant(_vehicle(), current=cur, seed=6), (0.0, 0.0, 0.4),
                    lambda k: np.array([20.0, 20.0, -30.0, -30.0]) if k < N // 2 else U[k]),
        # thrusters without lag (the state is the saturated command)
        "nolag": (Plant(_vehicle({"thruster_limits": {"time_constant": 0.0}}), current=cur, seed=7),
                  (0.0, 0.0, 3.0), lambda k: U[k] * 3.0),
        # the ideal 6-DOF actuator, no current (b stays 0, no draws)
        "ideal": (Plant(_vehicle(), actuator="ideal", seed=8), (0.0, 0.0, 0.2),
                  lambda k: np.array([5.0, 0.5, -2.0, 0.1, 0.3, 0.2])),
    }
    for name, (plant, pos, u_of_k) in cases.items():
        plant.reset(position=pos, euler=(0.1, -0.2, 0.3), nu=(0.2, 0.0, 0.05, 0.0, 0.01, 0.0))
        for key, a in _steps(plant, u_of_k, N).items():
            out[f"{name}.{key}"] = a
    # a failed thruster and a current change mid-run
    plant = Plant(_vehicle(), current=cur, seed=9)
    plant.reset(position=(0, 0, 5))
    a = _steps(plant, lambda k: U[k], N // 3)
    plant.thruster_mask = [1.0, 0.0, 1.0, 1.0]
    plant.current.change(B=[1.0, 0.2, 0.1, 0, 0, 0], b_max=[2, 2, 2, 0, 0, 0], velocity_ned=[0.0, 0.3, 0.0])
    c = _steps(plant, lambda k: U[k], N // 3)
    for key in a:
        out[f"events.{key}"] = np.concatenate([a[key], c[key]])
    # simulate() with the sensors (INS Gauss-Markov biases share the sensors' generator)
    sens = build_sensors(load_sensor_config(Path(ROOT) / "configs" / "sensors" / "default.yaml"), 3)
    plant = Plant(_vehicle(), current=cur, seed=10)
    plant.reset(position=(1.0, 2.0, 6.0))
    res = simulate(plant, N * plant.dt, lambda t, s: np.array([10.0, 11.0, 1.0, -1.0]) + 0.1 * s.nu[:4],
                   sens, control_dt=0.02)
    for key in ("t", "position", "quaternion", "euler", "nu", "thrust", "tau", "u", "b"):
        out[f"sim.{key}"] = getattr(res, key)
    for kind, smps in res.samples.items():
        for i, smp in enumerate(smps[:400]):
            for f in ("t_meas", "t_avail", "euler", "omega", "velocity", "position_dr", "depth",
                      "position", "sigma", "voltage", "current", "consumed_ah"):
                if hasattr(smp, f):
                    out.setdefault(f"sim.{kind}.{f}", []).append(np.asarray(getattr(smp, f), dtype=float))
    # a clamped Gauss-Markov process stepped alone (the sensors' path)
    gm = GaussMarkov.from_sigma(np.full(3, 5.0), np.full(3, 0.5), np.random.default_rng(11),
                                b0=np.array([0.1, 0.0, -0.1]), b_max=np.array([0.3, 0.2, np.inf]))
    out["gm"] = np.array([gm.step(0.01 if k % 7 else 0.02).copy() for k in range(N)])
    np.savez(sys.argv[2], **{k: np.asarray(v) for k, v in out.items()})


if __name__ == "__main__":
    main()
