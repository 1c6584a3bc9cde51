"""Compile (or load from numba's cache) the kernels a closed-loop run calls, before it starts:
the plant step, the INS sample, the observers' predictions (PCH, fused, Lyapunov), the EKF's
prediction and updates, the underactuated law's steps (bounded and thesis forms), the
chapter 4 PCH laws' step and the backstepping law's.
For processes whose runs would rather not start interpreted: campaign workers, and the test
session (on a cold cache, once for all its processes). Not needed elsewhere: on a cold cache
each kernel runs interpreted while a child compiles it (``auv/jit.py``)."""
from __future__ import annotations

import argparse
import itertools
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

VEHICLE = Path(__file__).resolve().parents[2] / "configs" / "vehicles" / "mares.yaml"


PARTS = ("plant", "ekf", "observers", "lyapunov", "laws", "backstepping")  # what ``--part`` names
# s to compile each on a cold cache here: ``--part P`` alone, less the 1.3 s of a process's
# start (imports, numba's first kernel) that a job pays once for all its parts
COLD_S = {"plant": 5.3, "ekf": 4.7, "observers": 2.8, "lyapunov": 3.0, "laws": 5.7,
          "backstepping": 4.4}


def compile_kernels(vehicle: Path = VEHICLE, parts: tuple[str, ...] = PARTS) -> float:
    """Call each kernel of ``parts`` once and wait until its compiled form is in use; the
    seconds it took. "plant": the plant step and the INS sample; "ekf": the EKF's prediction
    and updates; "observers": the PCH and fused observers' predictions; "lyapunov": the
    Lyapunov observer's; "laws": the underactuated laws' (bounded and thesis forms), the
    chapter 4 PCH law's and the actuation's; "backstepping": the backstepping law's step (a
    plain cached kernel: compiled where it is first called). Six parts, so that two jobs
    (``share``) can take nearly half each."""
    t0 = time.perf_counter()
    unknown = set(parts) - set(PARTS)
    if unknown:
        raise ValueError(f"unknown part(s) {sorted(unknown)}: expected {', '.join(PARTS)}")
    from auv.vehicle.model import VehicleModel, load_vehicle
    m = VehicleModel(load_vehicle(vehicle))
    warm = {"plant": _plant, "ekf": _ekf, "observers": _pch_observers, "lyapunov": _lyapunov, "laws": _laws,
            "backstepping": _backstepping}
    for part in parts:
        missed = [getattr(k, "disp", k).py_func.__name__ for k in warm[part](m) if not compiled(k)]
        if missed:
            raise RuntimeError(f"warm: {part}: {', '.join(missed)} not compiled (the warm-up "
                               f"did not call it again after its wait)")
    return time.perf_counter() - t0


def compiled(kernel) -> bool:
    """The kernel runs its compiled form: compiled or loaded from the cache in this process
    (under NUMBA_DISABLE_JIT or AUV_JIT=python there is nothing to compile). A plain numba
    dispatcher: it has a compiled signature."""
    from auv.jit import mode
    if mode() == "python" and hasattr(kernel, "fast"):
        return True
    if getattr(kernel, "fast", kernel) is None:
        return False
    sigs = getattr(getattr(kernel, "disp", kernel), "signatures", None)
    return sigs is None or len(sigs) > 0


def _plant(m) -> list:
    from plant_sim.integrator import plant_kernel
    from plant_sim.plant import Plant
    from sensors.ins import Ins
    from sensors.ins_kernel import ins_measure
    plant = Plant(m, dt=0.005)
    plant.reset()
    ins = Ins(np.random.default_rng(0))

    def an_ins_period() -> None:                 # a plant step or more, to the next INS sample
        plant.step(np.zeros(plant.n_u))
        while plant.state.t + 1e-9 < ins.next_meas:
            plant.step(np.zeros(plant.n_u))
        ins.poll(plant.state)
    return _call_wait_call(an_ins_period, [plant_kernel, ins_measure])


def _ekf(m) -> list:
    from autopilot.observers import kernels
    from autopilot.observers.ekf import EKF, EKFGains
    from auv.vehicle.messages import BeaconFix, DepthSample, InsSample
    z = np.zeros(6)
    samples = [InsSample(0.02, 0.02, z[:3], z[:3], z[:3], z[:3]), DepthSample(0.02, 0.02, 0.0),
               BeaconFix(0.02, 0.02, z[:3], 1.0)]
    return _call_wait_call(lambda: EKF(m, EKFGains(), z).update(0.02, samples, z),
                           [kernels.predict_step, kernels.ins_update_step, kernels.update_step])


def _pch_observers(m) -> list:
    from autopilot.observers import predict
    from autopilot.observers.fused import FusedObserver
    from autopilot.observers.pch import PCHObserver, PCHObserverGains
    z = np.zeros(6)

    def each_once() -> None:
        PCHObserver(m, PCHObserverGains(), z).update(0.02, [], z)
        FusedObserver(PCHObserver(m, PCHObserverGains(), z)).update(0.02, [], z)
    return _call_wait_call(each_once, [predict.pch_advance, predict.fused_tick])


def _lyapunov(m) -> list:
    from autopilot.observers import predict
    from autopilot.observers.lyapunov import LyapunovGains, LyapunovObserver
    z = np.zeros(6)
    return _call_wait_call(lambda: LyapunovObserver(m, LyapunovGains(), z).update(0.02, [], z),
                           [predict.lyapunov_advance])


def _laws(m) -> list:
    from autopilot import actuation_kernel
    from autopilot.allocation import PriorityAllocator
    from autopilot.control import pch_kernel, underactuated_kernel
    from autopilot.core import Actuation, ThrusterLag
    from autopilot.control.pch import PCHController, PCHGains
    from autopilot.control.underactuated import UnderactuatedGains, UnderactuatedPCH
    from autopilot.control.underactuated_bounded import BoundedUnderactuatedPCH
    from autopilot.guidance.trajectories import Reference
    z = np.zeros(6)
    law = BoundedUnderactuatedPCH(m, UnderactuatedGains(1.0, 10.0, np.zeros(6)))
    pch = PCHController(m, PCHGains(np.ones(6), np.ones(6)))
    thesis = UnderactuatedPCH(m, UnderactuatedGains(1.0, 10.0, np.zeros(6)))
    thr = m.params.thrusters
    alloc = PriorityAllocator(thr, [0, 2, 4, 5])
    act, lag = Actuation(thr, False, alloc), ThrusterLag(thr, 0.02)

    def each_once() -> None:
        act.actuate(z, lag)
        alloc(z)
        law.step(0.0, z, z, Reference(z, z, z, z), 0.02)
        pch.step(0.0, z, z, Reference(z, z, z, z), 0.02)
        thesis.step(0.0, z, z, Reference(z, z, z, z), 0.02)
    return _call_wait_call(each_once, [actuation_kernel.actuate, actuation_kernel.priority_forces,
                                       underactuated_kernel.bounded_step,
                                       underactuated_kernel.thesis_step, pch_kernel.pch_step])


def _call_wait_call(call, kernels: list) -> list:
    """``call`` (which calls each of ``kernels``), a wait for each kernel's compile, and
    ``call`` again: a kernel still queued behind another's compile at its wait is compiled
    at its next call (``BackgroundKernel.wait``), so every part makes one. The kernels."""
    call()
    for k in kernels:
        k.wait()
    call()
    return kernels


def _backstepping(m) -> list:
    from autopilot.control import _kernels
    from autopilot.control.backstepping import Backstepping, BacksteppingGains
    from autopilot.guidance.trajectories import Reference
    z, nu = np.zeros(6), np.array([1.0, 0, 0, 0, 0, 0])      # moving: the law divides by the speed
    law = Backstepping(m, BacksteppingGains(5.0, np.full(3, 500.0), np.full(2, 10.0), np.zeros(3)))
    law.step(0.0, z, nu, Reference(z, nu, z, z), 0.02)       # compiles it, or loads it from the cache
    return [_kernels.backstepping_step]


def share(parts: tuple[str, ...], jobs: int) -> list[list[str]]:
    """The parts per job so that the longest job is the shortest it can be (``COLD_S``; every
    assignment of a handful of parts is tried), each job's parts in ``PARTS`` order, the
    longest job first."""
    parts = tuple(q for q in PARTS if q in parts)
    n = min(jobs, len(parts))
    best: list[list[str]] | None = None
    for assign in itertools.product(range(n), repeat=len(parts)):
        out = [[q for q, j in zip(parts, assign) if j == k] for k in range(n)]
        if any(not job for job in out):
            continue
        out.sort(key=_seconds, reverse=True)
        if best is None or [_seconds(j) for j in out] < [_seconds(j) for j in best]:
            best = out                        # longest first: the longest job decides
    return best or []


def _seconds(job: list[str]) -> float:
    return sum(COLD_S[q] for q in job)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m auv.batch.warm", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=PARTS, action="append", default=None,
                    help="only this part's kernels (repeatable; default: all)")
    ap.add_argument("--jobs", type=int, default=1,
                    help="compile the parts in this many processes at once (default 1; 2 on two "
                         "cores: about 14.5 s instead of 26 s on a cold cache here)")
    args = ap.parse_args(argv)
    parts = tuple(args.part or PARTS)
    if args.jobs < 1:
        ap.error("--jobs must be >= 1")
    t0 = time.perf_counter()
    if args.jobs == 1 or len(parts) == 1:
        compile_kernels(parts=parts)
    else:                            # a process per job; a failure is the warm's failure
        procs = [subprocess.Popen([sys.executable, "-m", "auv.batch.warm",
                                   *(a for q in job for a in ("--part", q))])
                 for job in share(parts, args.jobs)]
        rcs = [p.wait() for p in procs]
        if any(rcs):
            print(f"warm: a part failed (exit codes {rcs})", file=sys.stderr)
            return 1
    print(f"kernels ready in {time.perf_counter() - t0:.1f} s ({', '.join(parts)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
