"""Benchmark of the process stack (issue 7), printing one table.

1. Lockstep real-time factor of the 800 s ch5_spiral run with the fused observer (output
   feedback: the processes only see sensors) over zenoh and over CAN frames, as a ratio to
   the in-process batch run of the same scenario measured in this invocation.
2. Realtime: sensor -> command latency (INS sample published by the plant -> the first
   command that could use it arrives back at the plant) at 50 Hz.
3. Realtime: the autopilot loop at 50, 200 and 400 Hz: achieved rate, deadlines skipped
   after stalls (hil/clock.py), lateness p50/p99/max, compute time, overruns; the plant's
   command timeouts and the autopilot's safe events. ``--load N`` runs N busy-loop processes
   (``while True: pass``) alongside the realtime runs (2 loads both cores).

    python benchmarks/bench_hil.py [--duration 800] [--rt-duration 15] [--rt-only] [--load 2]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from batch.closed_loop import run_closed_loop  # noqa: E402
from batch.scenario import load_scenario  # noqa: E402
from hil.launcher import launch  # noqa: E402

SC = ROOT / "configs" / "scenarios" / "ch5_spiral.yaml"
FUSED = {"sensors": "../sensors/default.yaml", "observer": {"type": "fused", "feedback": "estimate"}}


def stats(out: Path) -> tuple[dict, dict]:
    return (json.loads((out / "plant_stats.json").read_text()),
            json.loads((out / "autopilot_stats.json").read_text()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=800.0, help="lockstep runs, simulated s")
    ap.add_argument("--rt-duration", type=float, default=15.0, help="realtime runs, s")
    ap.add_argument("--rt-only", action="store_true", help="only the realtime runs")
    ap.add_argument("--load", type=int, default=0, metavar="N",
                    help="busy-loop processes running alongside the realtime runs")
    args = ap.parse_args()
    con = Console(width=120)
    over = {**FUSED, "duration": args.duration}
    if args.duration < 800:
        over["t_metrics_end"] = None
        over["reference"] = {"t_ramp": min(60.0, args.duration / 4)}
    tmp = Path(tempfile.mkdtemp(prefix="bench_hil_"))
    if not args.rt_only:
        lockstep(con, over, args.duration, tmp)
    realtime(con, args.rt_duration, args.load, tmp)
    con.print(f"(runs kept in {tmp})")


def lockstep(con: Console, over: dict, duration: float, tmp: Path) -> None:
    sc = load_scenario(SC, over)
    run_closed_loop(sc, duration=2.0)                        # numba cache warm
    t0 = time.perf_counter()
    res = run_closed_loop(sc)
    wall_batch = time.perf_counter() - t0
    rtf_batch = sc.duration / wall_batch
    con.print(f"in-process batch: {sc.duration:g} s in {wall_batch:.1f} s ({rtf_batch:.1f}x)")

    t = Table(title=f"process stack, ch5_spiral + fused observer ({duration:g} s, lockstep)")
    for c in ("run", "wall [s]", "real-time factor", "ratio to batch", "ticks", "RMS pos [m]"):
        t.add_column(c, justify="right")
    from batch.metrics import closed_loop_metrics
    t.add_row("in-process batch", f"{wall_batch:.1f}", f"{rtf_batch:.1f}x", "1", str(len(res.log["t"])),
              f"{closed_loop_metrics(sc, res)['rms_pos_error_m']:.3f}")
    for transport in ("zenoh", "can"):
        out = tmp / f"lockstep_{transport}"
        rcs = launch(SC, out, transport, "lockstep", over, timeout=duration * 2 + 300, echo=con.print)
        if rcs.get("plant") != 0 or rcs.get("autopilot") != 0:
            t.add_row(f"lockstep {transport}", "failed", str(rcs), "", "", "")
            continue
        from hil.launcher import collect
        m = collect(sc, out)["metrics"]
        ps, ast = stats(out)
        t.add_row(f"lockstep {transport}", f"{ps['wall_time_s']:.1f}", f"{ps['real_time_factor']:.1f}x",
                  f"{ps['real_time_factor'] / rtf_batch:.2f}", str(ast["loop"]["ticks"]),
                  f"{m['rms_pos_error_m']:.3f}")
    con.print(t)


def realtime(con: Console, rt_duration: float, load: int, tmp: Path) -> None:
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL)
            for _ in range(load)]
    try:
        _realtime(con, rt_duration, load, tmp)
    finally:
        for p in busy:
            p.kill()
            p.wait()


def _realtime(con: Console, rt_duration: float, load: int, tmp: Path) -> None:
    rt = Table(title=f"realtime, {rt_duration:g} s per run (zenoh), "
                     + (f"{load} busy-loop processes alongside" if load else "no added load"))
    for c in ("control rate", "achieved [Hz]", "ticks / skipped", "lateness p50 / p99 / max [ms]",
              "compute p50 / p99 [ms]", "overruns", "cmd timeouts / safe events",
              "sensor->command p50 / p99 / max [ms]"):
        rt.add_column(c, justify="right")
    for rate in (50.0, 200.0, 400.0):
        o = {**FUSED, "duration": rt_duration, "reference": {"t_ramp": rt_duration / 4},
             "t_metrics_end": None, "controller": {"rate": rate}}
        if rate == 400.0:
            o["plant"] = {"dt": 0.0025}                        # a whole number of plant steps per tick
        out = tmp / f"rt_{rate:g}"
        rcs = launch(SC, out, "zenoh", "realtime", o, timeout=rt_duration * 3 + 120, echo=con.print)
        if rcs.get("plant") != 0 or rcs.get("autopilot") != 0:
            rt.add_row(f"{rate:g} Hz", "failed", str(rcs), "", "", "", "", "")
            continue
        ps, ast = stats(out)
        lp, lat = ast["loop"], ps["sensor_to_command_ms"]
        rt.add_row(f"{rate:g} Hz", f"{lp['rate_hz']:.2f}", f"{lp['ticks']} / {lp['skipped_deadlines']}",
                   f"{lp['lateness_p50_ms']:.3f} / {lp['lateness_p99_ms']:.3f} / {lp['lateness_max_ms']:.2f}",
                   f"{lp['compute_p50_ms']:.3f} / {lp['compute_p99_ms']:.3f}", str(lp["overruns"]),
                   f"{ps['cmd_timeouts']} / {ast['safe_events']}",
                   f"{lat['p50']:.2f} / {lat['p99']:.2f} / {lat['max']:.2f}")
    con.print(rt)


if __name__ == "__main__":
    main()
