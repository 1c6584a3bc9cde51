"""Benchmark of the process stack (issue 7), printing one table.

1. Lockstep real-time factor of the 800 s ch5_spiral run with the fused observer (output
   feedback: the processes only see sensors) over zenoh and over CAN frames, as a ratio to
   the in-process batch run of the same scenario measured in this invocation, with the CPU
   both processes used per tick; over zenoh also without and with the waits' polling
   (``--spin-us``, alternated pairs: ``--spin-pairs``).
2. Realtime: sensor -> command latency (INS sample published by the plant -> the first
   command that could use it arrives back at the plant) at 50 Hz.
3. Realtime: the autopilot loop at 50, 200 and 400 Hz, and at 400 Hz with the loop at
   SCHED_FIFO (``--rt-priority``): achieved rate, deadlines skipped after stalls
   (auv/hil/clock.py), lateness p50/p99/max, compute time, overruns, the autopilot process's CPU
   use; the plant's command timeouts and the autopilot's safe events. Then a stall breakdown
   per run (auv/hil/stalls.py): the ticks late by more than 0.3 ms or overrunning, each by its
   largest cause (the previous tick, wake-up, GC, the log writer, a log flush, numba, an
   import, MAVLink, preemption, own compute), every GC pause, the log's writes.
   ``--compare-with DIR`` adds a 400 Hz run of the code in DIR (a checkout of an older
   commit) as "before". ``--load N`` runs N busy-loop processes (``while True: pass``)
   alongside the realtime runs (2 loads both cores).

    python benchmarks/bench_hil.py [--duration 800] [--rt-duration 15] [--rt-only] [--load 2]
                                   [--compare-with /tmp/wt_head]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from auv.batch.closed_loop import run_closed_loop  # noqa: E402
from auv.scenario import load_scenario  # noqa: E402
from auv.hil.launcher import launch  # noqa: E402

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
    ap.add_argument("--lockstep-only", action="store_true", help="only the lockstep runs")
    ap.add_argument("--load", type=int, default=0, metavar="N",
                    help="busy-loop processes running alongside the realtime runs")
    ap.add_argument("--rt-priority", type=int, default=20, metavar="N",
                    help="SCHED_FIFO priority of the autopilot loop in the FIFO run (default 20)")
    ap.add_argument("--mcap-pairs", type=int, default=1, metavar="N",
                    help="lockstep over zenoh with and without the MCAP logs, N alternated pairs "
                         "(the cost per pair and the median are printed; default 1)")
    ap.add_argument("--no-can", action="store_true", help="lockstep: skip the CAN run")
    ap.add_argument("--spin-pairs", type=int, default=1, metavar="N",
                    help="lockstep over zenoh without and with the waits' polling (--spin-us), N "
                         "alternated pairs (default 1; 0: none)")
    ap.add_argument("--spin-us", type=float, default=200.0, metavar="US",
                    help="the polling of the spin runs (default 200)")
    ap.add_argument("--rt-mcap-compare", action="store_true",
                    help="realtime: add the 400 Hz run with --no-mcap (npz chunks instead)")
    ap.add_argument("--compare-with", type=Path, default=None, metavar="DIR",
                    help="a checkout of older code: its 400 Hz realtime run is added as 'before'")
    args = ap.parse_args()
    con = Console(width=150)           # the lockstep table has 11 columns
    over = {**FUSED, "duration": args.duration}
    if args.duration < 800:
        over["t_metrics_end"] = None
        over["reference"] = {"t_ramp": min(60.0, args.duration / 4)}
    tmp = Path(tempfile.mkdtemp(prefix="bench_hil_"))
    if not args.rt_only:
        lockstep(con, over, args.duration, tmp, args.mcap_pairs, not args.no_can, args.spin_pairs,
                 args.spin_us)
    if not args.lockstep_only:
        realtime(con, args.rt_duration, args.load, tmp, args.compare_with, args.rt_priority,
                 args.rt_mcap_compare)
    con.print(f"(runs kept in {tmp})")


def lockstep(con: Console, over: dict, duration: float, tmp: Path, pairs: int = 1,
             can: bool = True, spin_pairs: int = 1, spin_us: float = 200.0) -> None:
    """Lockstep over zenoh and CAN beside the in-process batch run and beside the floor of
    each transport: two empty hops per tick (``auv/bus/pingpong.py``: a ping-pong of empty
    messages between two processes over the same transport), measured just before the run.
    A tick costs the batch run's compute plus the transport; the floor-bound factor is what
    the run would reach if its transport cost were that floor."""
    from auv.batch.metrics import closed_loop_metrics
    from auv.bus.pingpong import measure
    from auv.hil.launcher import collect
    sc = load_scenario(SC, over)
    run_closed_loop(sc, duration=2.0)                        # numba cache warm
    t0 = time.perf_counter()
    res = run_closed_loop(sc)
    wall_batch = time.perf_counter() - t0
    rtf_batch = sc.duration / wall_batch
    ticks = len(res.log["t"])
    tick_batch = 1e3 * wall_batch / ticks                    # ms of compute per control tick
    period = 1e3 / sc.control_rate
    con.print(f"in-process batch: {sc.duration:g} s in {wall_batch:.1f} s ({rtf_batch:.1f}x, "
              f"{tick_batch:.3f} ms per {period:g} ms tick)")

    t = Table(title=f"process stack, ch5_spiral + fused observer ({duration:g} s, {ticks} ticks, "
                    "lockstep)")
    for c in ("run", "wall [s]", "factor", "/ batch", "ms/tick", "CPU ms/tick", "transport ms/tick",
              "floor ms p50 / mean", "floor-bound", "plant work / wait, ap busy [ms]", "RMS [m]"):
        t.add_column(c, justify="right")
    t.add_row("batch", f"{wall_batch:.1f}", f"{rtf_batch:.1f}x", "1", f"{tick_batch:.3f}",
              "", "", "", "", "", f"{closed_loop_metrics(sc, res)['rms_pos_error_m']:.3f}")
    mcap_cost: dict[str, list[float]] = {}               # run -> ms per tick (MCAP on / off)
    # (name, transport, extra flags of both processes, pair group); the waits' polling is set
    # explicitly, so that the rows do not depend on the machine they run on (``--spin-us``)
    no_spin, spin = ["--spin-us", "0"], ["--spin-us", f"{spin_us:g}"]
    runs = [("zenoh", "zenoh", no_spin, "mcap"),
            ("zenoh --no-mcap", "zenoh", no_spin + ["--no-mcap"], "mcap")] * max(pairs, 1)
    runs += [("zenoh", "zenoh", no_spin, "spin"),
             (f"zenoh, spin {spin_us:g} us", "zenoh", spin, "spin")] * spin_pairs
    runs += [("can", "can", no_spin, "")] if can else []
    floors: dict[str, dict] = {}
    for i, (name, transport, extra, group) in enumerate(runs):
        if transport not in floors:
            floors[transport] = measure(transport, n=500, repeats=4, log_dir=tmp)
        floor = floors[transport]
        out = tmp / f"lockstep_{name.replace(' ', '_').replace(',', '')}_{i}"
        rcs = launch(SC, out, transport, "lockstep", over, timeout=duration * 2 + 300, echo=con.print,
                     extra_plant=extra, extra_autopilot=extra)
        if rcs.get("plant") != 0 or rcs.get("autopilot") != 0:
            t.add_row(name, "failed", str(rcs), *[""] * 8)
            continue
        m = collect(sc, out)["metrics"]
        ps, ast = stats(out)
        n = ast["loop"]["ticks"]
        per_tick = 1e3 * ps["wall_time_s"] / max(n, 1)
        bound = period / (tick_batch + floor["mean_ms"])
        split = (f"{ps['lockstep_work_ms']['mean']:.3f} / {ps['lockstep_wait_ms']['mean']:.3f}, "
                 f"{ast['lockstep_busy_ms']['mean']:.3f}")
        if group == "mcap":
            mcap_cost.setdefault(name, []).append(per_tick)
        cpu = 1e3 * (ps["cpu_time_s"] + ast["loop_cpu_s"]) / max(n, 1)     # both processes
        t.add_row(name, f"{ps['wall_time_s']:.1f}", f"{ps['real_time_factor']:.1f}x",
                  f"{ps['real_time_factor'] / rtf_batch:.2f}", f"{per_tick:.3f}", f"{cpu:.3f}",
                  f"{per_tick - tick_batch:.3f}", f"{floor['p50_ms']:.3f} / {floor['mean_ms']:.3f}",
                  f"{bound:.1f}x", split, f"{m['rms_pos_error_m']:.3f}")
    con.print(t)
    con.print("transport ms/tick: ms/tick minus the batch run's. floor: 2 empty hops (auv/bus/pingpong.py, "
              "measured just before the run); floor-bound: the factor with the batch compute plus the "
              "floor's mean. plant work: command in -> next tick out; wait: tick out -> command in; "
              "ap busy: tick in -> command out (means). CPU: both processes' loops, all their threads. "
              "spin: each wait polls that long before it sleeps (--spin-us; the other rows 0)")
    if len(mcap_cost) == 2:                       # the processes' MCAP logs (auv/hil/mcap_log.py)
        shares = []
        for on, off in zip(mcap_cost["zenoh"], mcap_cost["zenoh --no-mcap"]):
            shares.append(100 * (on - off) / off)
            con.print(f"MCAP logging (plant.mcap + autopilot.mcap, zenoh): {on:.3f} ms/tick on, "
                      f"{off:.3f} with --no-mcap: factor {off / on:.3f} (speed with / without), "
                      f"logging {on - off:+.3f} ms = {shares[-1]:+.1f} % of a tick")
        if len(shares) > 1:
            con.print(f"MCAP logging over {len(shares)} alternated pairs: median "
                      f"{sorted(shares)[len(shares) // 2]:+.1f} % of a tick (each: "
                      + ", ".join(f"{x:+.1f}" for x in shares) + ")")


def realtime(con: Console, rt_duration: float, load: int, tmp: Path,
             compare_with: Path | None = None, rt_priority: int = 20,
             mcap_compare: bool = False) -> None:
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL)
            for _ in range(load)]
    try:
        _realtime(con, rt_duration, load, tmp, compare_with, rt_priority, mcap_compare)
    finally:
        for p in busy:
            p.kill()
            p.wait()


def _rt_run(rate: float, rt_duration: float, out: Path, extra: list[str],
            root: Path | None = None, extra_plant: list[str] | None = None) -> dict | None:
    """One realtime run (zenoh); ``root``: run that checkout's code instead (the "before")."""
    o = {**FUSED, "duration": rt_duration, "reference": {"t_ramp": rt_duration / 4},
         "t_metrics_end": None, "controller": {"rate": rate}}
    if rate == 400.0:
        o["plant"] = {"dt": 0.0025}                        # a whole number of plant steps per tick
    if root is None:
        rcs = launch(SC, out, "zenoh", "realtime", o, timeout=rt_duration * 3 + 120,
                     echo=lambda *_: None, extra_autopilot=extra, extra_plant=extra_plant or [])
    else:                                                  # its own launcher, its own children
        code = ("import sys, json; sys.path.insert(0, sys.argv[1]); from pathlib import Path; "
                "from hil.launcher import launch; "
                "rcs = launch(Path(sys.argv[2]), Path(sys.argv[3]), 'zenoh', 'realtime', "
                "json.loads(sys.argv[4]), timeout=float(sys.argv[5]), echo=lambda *_: None); "
                "sys.exit(0 if rcs.get('plant') == 0 and rcs.get('autopilot') == 0 else 1)")
        env = {**os.environ, "PYTHONPATH": str(root)}
        r = subprocess.run([sys.executable, "-c", code, str(root), str(root / SC.relative_to(ROOT)),
                            str(out), json.dumps(o), str(rt_duration * 3 + 120)],
                           cwd=root, env=env)
        rcs = {"plant": r.returncode, "autopilot": r.returncode}
    if rcs.get("plant") != 0 or rcs.get("autopilot") != 0:
        return None
    ps, ast = stats(out)
    return {"plant": ps, "autopilot": ast}


def _realtime(con: Console, rt_duration: float, load: int, tmp: Path,
              compare_with: Path | None, rt_priority: int, mcap_compare: bool = False) -> None:
    """The loop at 50, 200 and 400 Hz with normal scheduling (``--rt-priority 0``), 400 Hz at
    SCHED_FIFO (``--rt-priority``, the autopilot's default where it may), and with ``compare_with`` 400 Hz on that checkout's code; then the
    stall breakdown of each run (auv/hil/stalls.py) and the autopilot process's CPU use."""
    rt = Table(title=f"realtime, {rt_duration:g} s per run (zenoh), "
                     + (f"{load} busy-loop processes alongside" if load else "no added load"))
    for c in ("run", "achieved [Hz]", "ticks / skipped", "lateness p50 / p99 / max [ms]",
              "compute p50 / p99 [ms]", "overruns", "cmd timeouts / safe events",
              "sensor->command p50 / p99 / max [ms]", "autopilot CPU [%]"):
        rt.add_column(c, justify="right")
    normal = ["--rt-priority", "0"]       # the autopilot's default is SCHED_FIFO where permitted
    runs = [(f"{r:g} Hz", r, normal, None) for r in (50.0, 200.0, 400.0)]
    if mcap_compare:                       # the same 400 Hz run without the MCAP logs
        runs.append(("400 Hz, --no-mcap", 400.0, [*normal, "--no-mcap"], None))
    runs.append((f"400 Hz, FIFO {rt_priority}", 400.0, ["--rt-priority", str(rt_priority)], None))
    if compare_with is not None:
        runs.insert(2, ("400 Hz, before", 400.0, [], compare_with))
    done = []
    for name, rate, extra, root in runs:
        res = _rt_run(rate, rt_duration, tmp / f"rt_{name.replace(' ', '').replace(',', '_')}",
                      extra, root, [x for x in extra if x == "--no-mcap"])
        if res is None:
            rt.add_row(name, "failed", "", "", "", "", "", "", "")
            continue
        ps, ast = res["plant"], res["autopilot"]
        lp, lat = ast["loop"], ps["sensor_to_command_ms"]
        cpu = ast.get("loop_cpu_s")
        rt.add_row(name, f"{lp['rate_hz']:.2f}", f"{lp['ticks']} / {lp['skipped_deadlines']}",
                   f"{lp['lateness_p50_ms']:.3f} / {lp['lateness_p99_ms']:.3f} / {lp['lateness_max_ms']:.2f}",
                   f"{lp['compute_p50_ms']:.3f} / {lp['compute_p99_ms']:.3f}", str(lp["overruns"]),
                   f"{ps['cmd_timeouts']} / {ast['safe_events']}",
                   f"{lat['p50']:.2f} / {lat['p99']:.2f} / {lat['max']:.2f}",
                   f"{100 * cpu / ast['loop_wall_s']:.0f}" if cpu else "")
        done.append((name, ast))
    con.print(rt)
    _stall_table(con, done)


def _stall_table(con: Console, done: list[tuple[str, dict]]) -> None:
    """Slow ticks (late > threshold or overrun) by their largest cause, with the largest
    lateness-or-overrun among them, then every GC pause and log write whether slow or not."""
    from auv.hil.stalls import CAUSES
    have = [(n, a) for n, a in done if a.get("stalls")]
    if not have:
        return
    thr = have[0][1]["stalls"]["threshold_ms"]
    t = Table(title=f"stall breakdown: ticks late by > {thr:g} ms or overrunning, by cause "
                    "(count / worst ms), auv/hil/stalls.py")
    t.add_column("cause")
    for n, _ in have:
        t.add_column(n, justify="right")
    for c in CAUSES:
        cells = []
        for _, a in have:
            x = a["stalls"]["slow_by_cause"].get(c)
            cells.append(f"{x['n']} / {x['max_ms']:.2f}" if x else "0")
        t.add_row(c, *cells)
    t.add_row("slow ticks", *(f"{a['stalls']['slow_ticks']} of {a['stalls']['ticks']}" for _, a in have))
    for g in ("gen0", "gen1", "gen2"):
        t.add_row(f"all GC pauses {g} (n / max ms)",
                  *(f"{a['stalls']['gc_pauses'][g]['n']} / {a['stalls']['gc_pauses'][g]['max_ms']:.2f}"
                    for _, a in have))
    t.add_row("numba compiler lock (n / max ms)",
              *(f"{a['stalls']['numba_compiler_lock']['n']} / {a['stalls']['numba_compiler_lock']['max_ms']:.2f}"
                for _, a in have))
    t.add_row("ticks that imported a module", *(str(a["stalls"]["runtime_import_ticks"]) for _, a in have))
    npz = [(a.get("log") or {}) for _, a in have]      # the npz chunks (--no-mcap) only
    t.add_row("npz log flush on the loop, max (ms)",
              *(f"{g['loop_flush_max_ms']:.2f}" if "loop_flush_max_ms" in g else "(MCAP)" for g in npz))
    t.add_row("npz chunk write, max (ms) (writer thread)",
              *(f"{g['write_max_ms']:.1f}" + ("" if g.get("writer_thread") else " (loop)")
                if "write_max_ms" in g else "(MCAP)" for g in npz))
    con.print(t)


if __name__ == "__main__":
    main()
