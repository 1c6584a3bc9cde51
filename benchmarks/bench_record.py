"""Cost of the MCAP log (``auv.record``) against the in-process control tick.

Default: the ``ch5_spiral`` scenario with sensors and the fused observer (as
``bench_tick.py``), 50 Hz ticks of 4 plant steps. In one process, after a warm-up:

- **off**: ``run_closed_loop`` without a log (the real-time factor to compare with);
- **after**: that run's arrays written to an MCAP as ``auv sim`` does (``record_closed_loop``,
  every message through the same Recorder calls a process makes), timed on its own;
- **in loop**: the same run with the log written as it goes, as the processes do: the plant's
  truth after every step, each sensor sample as released, the autopilot's row every tick
  (``Recorder.autopilot_sink``), the viewer topics at 10 Hz; once packing each message as it
  comes, once with ``Recorder(buffer_rows=N)`` (rows packed a block at a time).

It prints the factor (simulated s per wall s) with the MCAP off and on, and the logging cost
per control tick (wall and CPU; the CPU figure is the one that does not count the time the
process waited for a core on a shared machine) as a share of a tick, then the cost of each
``log_*`` call.

    python benchmarks/bench_record.py                  # 200 s
    python benchmarks/bench_record.py --duration 800 --compression zstd
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[1]
OBSERVER = {"sensors": "../sensors/default.yaml", "observer": {"type": "fused", "feedback": "estimate"}}


def timed(f):
    c0, w0 = time.process_time(), time.perf_counter()
    out = f()
    return out, time.perf_counter() - w0, time.process_time() - c0


class Tee:
    """The autopilot's log row into a MemoryLog (as batch keeps it) and into the recorder."""

    def __init__(self, a, b) -> None:
        self.a, self.b = a, b

    def append(self, **row) -> None:
        self.a.append(**row)
        self.b.append(**row)

    def append_row(self, keys, values) -> None:
        self.a.append_row(keys, values)
        self.b.append_row(keys, values)


def in_loop(sc, duration: float, path: Path, compression, buffer_rows: int = 0):
    """run_closed_loop with the recorder hooked into the loop (then restored); with
    ``buffer_rows``, the Recorder packs its per-step / per-tick rows a block at a time."""
    cl = importlib.import_module("auv.batch.closed_loop")
    from auv.batch.record import recorder_for
    from auv.vehicle.kinematics import quat_to_euler
    rec = recorder_for(sc, path, "bench", compression=compression, buffer_rows=buffer_rows)
    build_autopilot, build_plant = cl.build_autopilot, cl.build_plant

    def autopilot(sc_, log):
        ap = build_autopilot(sc_, Tee(log, rec.autopilot_sink()))
        feed = ap.feed

        def feed_and_log(samples):
            feed(samples)
            for s in samples:
                rec.log_sample(s)
        ap.feed = feed_and_log
        return ap

    def plant(sc_):
        p = build_plant(sc_)
        step = p.step
        B = None if p.ideal else p.model.params.thrusters.B_T

        def step_and_log(u):
            step(u)
            x = p.x
            thr = x[13:]
            rec.log_truth(p.t, x[0:3], x[3:7], quat_to_euler(x[3:7]), x[7:13], thr,
                          u if B is None else B @ thr, u, p.current.b)
        p.step = step_and_log
        return p

    cl.build_autopilot, cl.build_plant = autopilot, plant
    try:
        res = cl.run_closed_loop(sc, duration=duration)
        rec.close(end={"wall_time_s": res.sim.wall_time_s}, t=float(res.sim.t[-1]))
    finally:
        cl.build_autopilot, cl.build_plant = build_autopilot, build_plant
    return res, rec


def per_call(f, n: int = 3000, repeat: int = 5) -> float:
    """µs of CPU per call (min over batches)."""
    best = float("inf")
    for _ in range(repeat):
        c0 = time.process_time()
        for _ in range(n):
            f()
        best = min(best, (time.process_time() - c0) / n)
    return best * 1e6


def calls(tmp: Path, compression) -> dict[str, float]:
    from auv.record.recorder import Recorder, VehicleGeometry
    from auv.vehicle.messages import InsSample
    from auv.vehicle.mission import Origin
    veh = VehicleGeometry(1.5, 0.2, np.zeros((4, 3)), np.tile([1.0, 0, 0], (4, 1)), 10.0)
    rec = Recorder(tmp / "calls.mcap", vehicle=veh, origin=Origin(41.18, -8.6),
                   compression=compression)
    z3, z4, z6, q = np.zeros(3), np.ones(4), np.zeros(6), np.array([1.0, 0, 0, 0])
    ins = InsSample(1.0, 1.001, z3, z3, z3, z3, seq=3)
    clock = iter(range(10 ** 9))
    out = {
        "log_truth (no view)": per_call(lambda: rec.log_truth(1.0, z3, q, z3, z6, z4, z6, z4, z6)),
        "log_estimate (no view)": per_call(lambda: rec.log_estimate(1.0, z6, z6, 1, 0)),
        "log_reference (no view)": per_call(lambda: rec.log_reference(1.0, z6, z6)),
        "log_command": per_call(lambda: rec.log_command(1.0, z6, z4, z6, 1.0, ())),
        "log_sample (ins)": per_call(lambda: rec.log_sample(ins)),
        "log_truth + viewer (tf, pose, scene, fix)":
            per_call(lambda: rec.log_truth(next(clock) * 1.0, z3, q, z3, z6, z4, z6, z4, z6), n=500),
        "log_text (foxglove.Log)": per_call(lambda: rec.log_text(1.0, "mode AUTO"), n=1000),
        "log_json (event)": per_call(lambda: rec.log_json("/events/mode", 1.0, {"mode": "AUTO"}), n=1000),
    }
    rec.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=200.0, help="s simulated (default 200)")
    ap.add_argument("--scenario", default="configs/scenarios/ch5_spiral.yaml")
    ap.add_argument("--compression", default="none", choices=("lz4", "zstd", "none"),
                    help="chunk compression (default none, as auv sim and the processes write)")
    ap.add_argument("--buffer-rows", type=int, default=32, help="Recorder(buffer_rows=...) of "
                    "the buffered in-loop run")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each kind, the best kept")
    ap.add_argument("--json", action="store_true", help="also print the figures as one JSON line")
    ap.add_argument("--after-only", action="store_true", help="only the after-run log (what "
                    "auv sim writes): no in-loop runs, no per-call table")
    args = ap.parse_args()
    comp = None if args.compression == "none" else args.compression
    from auv.batch.closed_loop import run_closed_loop
    from auv.batch.record import record_closed_loop, recorder_for
    from auv.scenario import load_scenario
    sc = load_scenario(HERE / args.scenario, dict(OBSERVER))
    d = args.duration
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        run_closed_loop(sc, duration=2.0)                       # numba caches, first calls
        in_loop(sc, 2.0, tmp / "warm.mcap", comp)
        best: dict[str, tuple[float, float]] = {}
        shares: list[float] = []                 # per repeat: after-run CPU / that run's CPU

        def keep(name, w, c):
            w0, c0 = best.get(name, (np.inf, np.inf))
            best[name] = (min(w0, w), min(c0, c))

        for _ in range(args.repeat):            # alternated, the best of each: a shared machine
            res, w, c = timed(lambda: run_closed_loop(sc, duration=d))
            keep("off", w, c)
            ticks = len(res.log["t"])
            c_run = c
            _, w, c = timed(lambda: record_closed_loop(
                recorder_for(sc, tmp / "after.mcap", "bench", compression=comp), res))
            keep("after", w, c)
            shares.append(c / c_run)
            _, w, c = timed(lambda: record_closed_loop(
                recorder_for(sc, tmp / "noview.mcap", "bench", compression=comp, view_rate=0), res))
            keep("after, no viewer topics", w, c)
            if args.after_only:
                continue
            (res_l, rec_l), w, c = timed(lambda: in_loop(sc, d, tmp / "loop.mcap", comp))
            keep("in loop", w, c)
            _, w, c = timed(lambda: in_loop(sc, d, tmp / "buffered.mcap", comp, args.buffer_rows))
            keep("in loop, buffered", w, c)
            assert len(res_l.log["t"]) == ticks
            assert np.array_equal(res_l.sim.position, res.sim.position)   # logging changes nothing
        size = {p.name: p.stat().st_size for p in tmp.glob("*.mcap")}
        per = {} if args.after_only else calls(tmp, comp)
    nan2 = (math.nan, math.nan)
    (w_off, c_off), (w_rec, c_rec), (w_nv, c_nv), (w_on, c_on), (w_bu, c_bu) = (
        best["off"], best["after"], best["after, no viewer topics"], best.get("in loop", nan2),
        best.get("in loop, buffered", nan2))
    tick_w, tick_c = 1e6 * w_off / ticks, 1e6 * c_off / ticks
    fig = {
        "scenario": args.scenario, "duration_s": d, "ticks": ticks, "compression": args.compression,
        "off": {"wall_s": w_off, "cpu_s": c_off, "factor": d / w_off, "factor_cpu": d / c_off,
                "us_per_tick": tick_w, "cpu_us_per_tick": tick_c},
        "after_run": {"wall_s": w_rec, "cpu_s": c_rec, "factor": d / (w_off + w_rec),
                      "us_per_tick": 1e6 * w_rec / ticks, "cpu_us_per_tick": 1e6 * c_rec / ticks,
                      "share_cpu": c_rec / c_off, "mcap_bytes": size.get("after.mcap"),
                      "no_viewer_cpu_us_per_tick": 1e6 * c_nv / ticks},
        "in_loop": {"wall_s": w_on, "cpu_s": c_on, "factor": d / w_on, "factor_cpu": d / c_on,
                    "us_per_tick": 1e6 * (w_on - w_off) / ticks,
                    "cpu_us_per_tick": 1e6 * (c_on - c_off) / ticks,
                    "share_cpu": (c_on - c_off) / c_off, "mcap_bytes": size.get("loop.mcap"),
                    "messages": None if args.after_only else sum(rec_l.counts.values())},
        "in_loop_buffered": {"buffer_rows": args.buffer_rows, "wall_s": w_bu, "cpu_s": c_bu,
                             "factor": d / w_bu, "cpu_us_per_tick": 1e6 * (c_bu - c_off) / ticks,
                             "share_cpu": (c_bu - c_off) / c_off},
        "per_call_cpu_us": per,
    }
    print(f"{args.scenario}, {d:g} s, {ticks} ticks, compression {args.compression}, "
          f"best of {args.repeat}")
    print(f"  MCAP off:            factor {d / w_off:6.1f} x realtime (CPU {d / c_off:6.1f}), "
          f"tick {tick_w:6.0f} us wall, {tick_c:6.0f} us CPU")
    a = fig["after_run"]
    print(f"  MCAP after the run:  factor {a['factor']:6.1f} x realtime, logging "
          f"{a['us_per_tick']:5.1f} us wall / {a['cpu_us_per_tick']:5.1f} us CPU per tick "
          f"= {100 * a['share_cpu']:4.1f} % of a tick (CPU), {a['mcap_bytes'] / 1e6:.1f} MB; "
          f"without the viewer topics {1e6 * c_nv / ticks:5.1f} us CPU = {100 * c_nv / c_off:4.1f} %")
    med = sorted(shares)[len(shares) // 2]
    fig["after_run"]["share_cpu_pairs"] = shares
    fig["after_run"]["share_cpu_median"] = med
    print(f"  MCAP after the run, each run against the run it logs (the share least moved by a "
          f"shared machine's drift): median {100 * med:4.1f} % of a tick (each: "
          + ", ".join(f"{100 * x:.1f}" for x in shares) + ")")
    b = fig["in_loop"]
    if args.after_only:
        if args.json:
            print(json.dumps(fig))
        return
    print(f"  MCAP in the loop:    factor {d / w_on:6.1f} x realtime (CPU {d / c_on:6.1f}), logging "
          f"{b['us_per_tick']:5.1f} us wall / {b['cpu_us_per_tick']:5.1f} us CPU per tick "
          f"= {100 * b['share_cpu']:4.1f} % of a tick (CPU), {b['messages'] / ticks:.1f} messages/tick")
    c = fig["in_loop_buffered"]
    print(f"  ... buffered ({args.buffer_rows} rows): factor {d / w_bu:6.1f} x realtime, logging "
          f"{c['cpu_us_per_tick']:5.1f} us CPU per tick = {100 * c['share_cpu']:4.1f} % of a tick (CPU)")
    print("  per call (CPU us, a tight loop: the in-loop figures above are the real ones):")
    for k, v in per.items():
        print(f"    {k:<44} {v:7.1f}")
    if args.json:
        print(json.dumps(fig))


if __name__ == "__main__":
    main()
