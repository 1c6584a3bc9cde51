"""Observer benchmark: microseconds of CPU per update() (one 50 Hz step with an INS sample, a
depth sample every 5th step and a beacon fix every 50th) for each observer, this checkout's
code against an old copy measured in a subprocess in the same invocation, and their ratio.
Target (issue 15): <= 25 us per update, on this 2-core machine (where the issue measured
42-99 us). Each figure is the minimum over ``--repeats`` runs of ``--n`` updates
(``time.thread_time``: the CPU time of the thread that runs the updates). Prints figures only.

Each run builds its observer first, and building the Lyapunov observer (its gain design in
scipy) leaves one of OpenBLAS's worker threads spinning for up to a second: measured with the
process's CPU time, as this benchmark did, that doubled every figure taken in the second after
it (the runs go round the observers, so most of them), and on the 2-core machine the spinning
worker slows the measuring thread too (PCH 18-19 us instead of 9). The benchmark therefore runs
with one BLAS thread (``OPENBLAS_NUM_THREADS=1``, set before numpy loads, in both
interpreters). The observers' updates make no BLAS call large enough to be threaded.

    python benchmarks/bench_observers.py                       # old = commit 625a81c (git archive)
    python benchmarks/bench_observers.py --old /tmp/wt_head    # old = a checkout on disk
    python benchmarks/bench_observers.py --no-old              # this checkout only
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

os.environ["OPENBLAS_NUM_THREADS"] = "1"     # before numpy loads (see the module doc)

ROOT = Path(__file__).resolve().parents[1]
OLD_REV = "625a81c"          # the code before issue 15

NAMES = {
    "pch": "PCH (INS + depth)",
    "fused": "fused (PCH + INS DR + body-frame drift KF, 4 states)",
    "fused_model_ned": "fused, old form (model DR, NED drift)",
    "lyapunov": "Lyapunov (fixes + attitude)",
    "ekf": "EKF (18 states: + INS attitude / velocity bias)",
}


class Bench:
    """The observers of the checkout at ``root`` (imported from there) and a fixed input stream;
    ``run(name)`` is the CPU time of one run of ``n`` updates, in us per update."""

    def __init__(self, root: Path, n: int) -> None:
        sys.path.insert(0, str(root))
        import numpy as np

        import autopilot.observers.pch as pch_module
        from autopilot.observers.ekf import EKF, EKFGains
        from autopilot.observers.fused import FusedGains, FusedObserver
        from autopilot.observers.lyapunov import LyapunovGains, LyapunovObserver
        from autopilot.observers.pch import PCHObserver, PCHObserverGains
        from auv.vehicle.messages import BeaconFix, DepthSample, InsSample
        from auv.vehicle.model import VehicleModel, load_vehicle
        if not Path(pch_module.__file__).resolve().is_relative_to(root.resolve()):
            raise RuntimeError(f"imported {pch_module.__file__}, not the checkout at {root}")
        m = VehicleModel(load_vehicle(root / "configs" / "vehicles" / "mares.yaml"))
        eta0 = np.array([0.0, 0, 5, 0, 0, 0])
        nu0 = np.array([1.0, 0, 0, 0, 0, 0])
        self.makers = {
            "pch": lambda: PCHObserver(m, PCHObserverGains(), eta0, nu0),
            "fused": lambda: FusedObserver(PCHObserver(m, PCHObserverGains(), eta0, nu0)),
            "fused_model_ned": lambda: FusedObserver(PCHObserver(m, PCHObserverGains(), eta0, nu0),
                                                     FusedGains(dead_reckoning="model", drift_frame="ned")),
            "lyapunov": lambda: LyapunovObserver(m, LyapunovGains(), eta0, nu0),
            "ekf": lambda: EKF(m, EKFGains(), eta0, nu0),
        }
        self.tau = np.array([4.0, 0, 0, 0, 0, 0.1])
        self.stream = []                         # made once, outside the timing
        t = 0.0
        for k in range(n):
            t += 0.02
            s = [InsSample(t, t, np.array([0.0, 0.0, 0.02 * t]), np.array([0, 0, 0.02]), np.array([1.0, 0, 0]),
                           np.array([t, 0.0, 5.0]))]
            if k % 5 == 0:
                s.append(DepthSample(t, t, 5.0))
            if k % 50 == 0:
                s.append(BeaconFix(t - 0.3, t, np.array([t, 0.0, 5.0]), 0.3))
            self.stream.append((t, s))
        for name in self.makers:                 # JIT compile / cache load outside the timing
            self.run(name, self.stream[:60])

    def run(self, name: str, stream=None) -> float:
        obs = self.makers[name]()
        stream = self.stream if stream is None else stream
        tau = self.tau
        c0 = time.thread_time()
        for t, s in stream:
            obs.update(t, s, tau)
        return (time.thread_time() - c0) / len(stream) * 1e6


def old_checkout(args: argparse.Namespace, tmp: Path) -> Path | None:
    if args.no_old:
        return None
    if args.old:
        return Path(args.old)
    with tempfile.TemporaryFile() as fh:         # git archive: reads the object store only
        subprocess.run(["git", "-C", str(ROOT), "archive", args.old_rev], stdout=fh, check=True)
        fh.seek(0)
        with tarfile.open(fileobj=fh) as tar:
            tar.extractall(tmp, filter="data")
    return tmp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="updates per run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--old", help="directory of the old checkout (default: git archive of --old-rev)")
    ap.add_argument("--old-rev", default=OLD_REV)
    ap.add_argument("--no-old", action="store_true")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:                               # the old code in its own interpreter: one run per
        bench = Bench(Path(args.child), args.n)  # line on stdin (an observer's name)
        print("ready", flush=True)
        for line in sys.stdin:
            print(f"{bench.run(line.strip()):.6f}", flush=True)
        return
    from rich.console import Console
    from rich.table import Table
    new_bench = Bench(ROOT, args.n)
    old: dict[str, float] | None = None
    new = dict.fromkeys(NAMES, float("inf"))
    with tempfile.TemporaryDirectory() as tmp:
        old_root = old_checkout(args, Path(tmp))
        child = None
        if old_root is not None:
            old = dict.fromkeys(NAMES, float("inf"))
            child = subprocess.Popen([sys.executable, __file__, "--child", str(old_root), "--n", str(args.n)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=tmp)
            assert child.stdout.readline().strip() == "ready"
        try:                                     # old and new runs interleaved: the same load
            for _ in range(args.repeats):
                for key in NAMES:
                    if child is not None:
                        child.stdin.write(key + "\n")
                        child.stdin.flush()
                        old[key] = min(old[key], float(child.stdout.readline()))
                    new[key] = min(new[key], new_bench.run(key))
        finally:
            if child is not None:
                child.stdin.close()
                child.wait(timeout=60)
    t = Table(title=f"observer update() at 50 Hz: us of CPU per update (min of {args.repeats} x {args.n})")
    t.add_column("observer")
    if old:
        t.add_column("old", justify="right")
    t.add_column("new", justify="right")
    if old:
        t.add_column("old / new", justify="right")
    for key, name in NAMES.items():
        row = [name] + ([f"{old[key]:.0f}"] if old else []) + [f"{new[key]:.0f}"]
        if old:
            row.append(f"{old[key] / new[key]:.1f}x")
        t.add_row(*row)
    Console(width=120).print(t)


if __name__ == "__main__":
    main()
