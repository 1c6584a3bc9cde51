"""Cold start: how long a first run waits before its first plant step, with an empty numba
cache (a fresh install), and how long the whole run takes, for each ``AUV_JIT`` mode
(auv/jit.py): ``background`` (the default: interpreted steps while a child compiles)
against ``wait`` (compile first, the behaviour before). Then the same run with the cache the
cold run left (warm). Each run is a fresh interpreter (``python -c``) with its own empty
NUMBA_CACHE_DIR; the clock starts at the process's creation, so the imports are counted.

    python benchmarks/bench_cold_start.py [--scenario configs/scenarios/field.yaml]
                                          [--duration 60] [--repeat 1]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

RUN = r"""
import json, sys, time, psutil
t_proc = psutil.Process().create_time()
from pathlib import Path
sys.path.insert(0, sys.argv[1])
import plant_sim.integrator as I
from auv.jit import BackgroundKernel
k = I.plant_kernel
first = []                        # the first plant step
first_call = {}                   # kernel -> s from the process's creation to its first call
orig = BackgroundKernel.__call__
def timed(self, *a):
    first_call.setdefault(self, time.time() - t_proc)
    y = orig(self, *a)
    if not first and self is k:
        first.append(time.time() - t_proc)
    return y
BackgroundKernel.__call__ = timed
from auv.scenario import load_scenario
from auv.batch.closed_loop import run_closed_loop
sc = load_scenario(Path(sys.argv[2]))
r = run_closed_loop(sc, duration=float(sys.argv[3]))
end = time.time() - t_proc
switches = [t + kn.switched_at for kn, t in first_call.items() if kn.switched_at is not None]
print(json.dumps({"first_step_s": first[0], "run_end_s": end, "switched_after_s": k.switched_at,
                  "kernels": len(first_call), "compiled": len(switches),
                  "all_compiled_s": max(switches) if len(switches) == len(first_call) else None,
                  "rms": float(r.metrics["rms_pos_error_m"]) if hasattr(r, "metrics") else None}))
"""


def run(mode: str, cache: str, scenario: Path, duration: float) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, AUV_JIT=mode)
    out = subprocess.run([sys.executable, "-c", RUN, str(ROOT), str(scenario), str(duration)],
                         env=env, capture_output=True, text=True, timeout=1800, cwd=str(ROOT))
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-3000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", type=Path, default=ROOT / "configs" / "scenarios" / "field.yaml")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated s")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    from rich.console import Console
    from rich.table import Table
    con = Console()
    t = Table(title=f"cold start: {args.scenario.name}, {args.duration:g} s in-process, empty numba cache")
    for c in ("run", "first plant step [s]", "compiled plant kernel from [s after the first step]",
              "kernels compiled in the run, all by [s]", "run done [s]"):
        t.add_column(c, justify="left" if c == "run" else "right")
    for i in range(args.repeat):
        for mode in ("wait", "background"):
            with tempfile.TemporaryDirectory() as cache:
                cold = run(mode, cache, args.scenario, args.duration)
                warm = run(mode, cache, args.scenario, args.duration)
            for label, r in (("cold", cold), ("warm", warm)):
                sw, al = r["switched_after_s"], r["all_compiled_s"]
                t.add_row(f"{mode}, {label}", f"{r['first_step_s']:.1f}",
                          "-" if sw is None else f"{sw:.1f}", f"{r['compiled']} of {r['kernels']}" + ("" if al is None else f", {al:.1f}"),
                          f"{r['run_end_s']:.1f}")
            con.print(f"[{i + 1}/{args.repeat}] {mode}: cold {cold}, warm {warm}")
    con.print(t)


if __name__ == "__main__":
    main()
