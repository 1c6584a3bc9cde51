"""Compile (or load from numba's cache) the kernels a closed-loop run calls, before it starts:
the plant step, the INS sample, the observers' predictions (PCH, fused, Lyapunov), the EKF's
prediction and updates, the underactuated law's steps (bounded and thesis forms) and the
chapter 4 PCH laws' step.
For processes whose runs would rather not start interpreted: campaign workers, and the test
session (on a cold cache, once for all its processes). Not needed elsewhere: on a cold cache
each kernel runs interpreted while a child compiles it (``auv/jit.py``)."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

VEHICLE = Path(__file__).resolve().parents[2] / "configs" / "vehicles" / "mares.yaml"


def compile_kernels(vehicle: Path = VEHICLE) -> float:
    """Call each kernel once and wait until its compiled form is in use; the seconds it took."""
    t0 = time.perf_counter()
    from autopilot.control import pch_kernel, underactuated_kernel
    from autopilot.control.pch import PCHController, PCHGains
    from autopilot.control.underactuated import UnderactuatedGains, UnderactuatedPCH
    from autopilot.control.underactuated_bounded import BoundedUnderactuatedPCH
    from autopilot.guidance.trajectories import Reference
    from autopilot.observers import kernels, predict
    from autopilot.observers.ekf import EKF, EKFGains
    from autopilot.observers.fused import FusedObserver
    from autopilot.observers.lyapunov import LyapunovGains, LyapunovObserver
    from autopilot.observers.pch import PCHObserver, PCHObserverGains
    from auv.vehicle.messages import BeaconFix, DepthSample, InsSample
    from auv.vehicle.model import VehicleModel, load_vehicle
    from plant_sim.integrator import plant_kernel
    from plant_sim.plant import Plant
    from sensors.ins import Ins
    from sensors.ins_kernel import ins_measure
    m = VehicleModel(load_vehicle(vehicle))
    plant = Plant(m, dt=0.005)
    plant.reset()
    for _ in range(5):
        plant.step(np.zeros(plant.n_u))
    ins = Ins(np.random.default_rng(0))
    ins.poll(plant.state)
    plant.step(np.zeros(plant.n_u))
    ins.poll(plant.state)
    z = np.zeros(6)
    PCHObserver(m, PCHObserverGains(), z).update(0.02, [], z)
    FusedObserver(PCHObserver(m, PCHObserverGains(), z)).update(0.02, [], z)
    LyapunovObserver(m, LyapunovGains(), z).update(0.02, [], z)
    ekf_samples = [InsSample(0.02, 0.02, z[:3], z[:3], z[:3], z[:3]), DepthSample(0.02, 0.02, 0.0),
                   BeaconFix(0.02, 0.02, z[:3], 1.0)]
    EKF(m, EKFGains(), z).update(0.02, ekf_samples, z)
    law = BoundedUnderactuatedPCH(m, UnderactuatedGains(1.0, 10.0, np.zeros(6)))
    law.step(0.0, z, z, Reference(z, z, z, z), 0.02)
    pch = PCHController(m, PCHGains(np.ones(6), np.ones(6)))
    pch.step(0.0, z, z, Reference(z, z, z, z), 0.02)
    thesis = UnderactuatedPCH(m, UnderactuatedGains(1.0, 10.0, np.zeros(6)))
    thesis.step(0.0, z, z, Reference(z, z, z, z), 0.02)
    for k in (plant_kernel, ins_measure, predict.pch_advance, predict.fused_tick, predict.lyapunov_advance,
              kernels.predict_step, kernels.ins_update_step, kernels.update_step,
              underactuated_kernel.bounded_step, underactuated_kernel.thesis_step, pch_kernel.pch_step):
        k.wait()
    # each kernel once more: the ones that waited in the queue compile here
    PCHObserver(m, PCHObserverGains(), z).update(0.02, [], z)
    FusedObserver(PCHObserver(m, PCHObserverGains(), z)).update(0.02, [], z)
    LyapunovObserver(m, LyapunovGains(), z).update(0.02, [], z)
    EKF(m, EKFGains(), z).update(0.02, ekf_samples, z)
    law.step(0.0, z, z, Reference(z, z, z, z), 0.02)
    pch.step(0.0, z, z, Reference(z, z, z, z), 0.02)
    thesis.step(0.0, z, z, Reference(z, z, z, z), 0.02)
    return time.perf_counter() - t0


if __name__ == "__main__":
    print(f"kernels ready in {compile_kernels():.1f} s")
