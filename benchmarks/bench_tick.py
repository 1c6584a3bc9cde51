"""Per-tick breakdown of the in-process closed loop (``auv.batch.closed_loop.run_closed_loop``).

Default: the 800 s ``ch5_spiral`` scenario with sensors and the fused observer in output
feedback (what ``auv hil ch5_spiral.yaml --observer fused`` flies), 50 Hz control ticks of
4 plant steps each. Two runs after a short warm-up (numba caches loaded):
- a plain run: wall and CPU time, real-time factor (the figure to quote);
- an instrumented run: every stage wrapped with ``time.perf_counter`` (not cProfile), the
  time of a stage exclusive of the stages it calls (the plant's ``state`` inside the sensor
  release counts as plant), printed in µs per control tick and % of the tick. The loop rest
  is the instrumented run's wall time minus every stage; it includes the wrappers' own cost
  (shown: calibrated per call). On a shared machine the wall clock also counts the time the
  process waited for a core: the "≈ CPU µs" column spreads the plain run's CPU time per tick
  over the stages by their shares, and the real-time factor is also given on CPU time.

    python benchmarks/bench_tick.py                       # this tree, 800 s
    python benchmarks/bench_tick.py --duration 100
    python benchmarks/bench_tick.py --root /tmp/wt_base   # another checkout of the stack
    python benchmarks/bench_tick.py --duration 100 --compare /tmp/wt_head /tmp/wt_base

``--compare`` runs this tree and each ROOT one after another, each in its own process (two
copies of the stack never share an interpreter), and prints the ratios.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
OBSERVER = {"sensors": "../sensors/default.yaml", "observer": {"type": "fused", "feedback": "estimate"}}
STAGES = ("observer", "guidance", "law", "allocation", "lag", "log row", "autopilot (own)",
          "sensor release", "plant", "loop rest")


class Stages:
    """Exclusive perf_counter time per stage: a stage's time excludes the wrapped stages
    it calls (a stack of child times)."""

    def __init__(self) -> None:
        self.acc: dict[str, float] = {k: 0.0 for k in STAGES}
        self.calls: dict[str, int] = {k: 0 for k in STAGES}
        self._child: list[float] = []

    def wrap(self, name: str, fn):
        acc, calls, child, clock = self.acc, self.calls, self._child, time.perf_counter

        def timed(*a, **k):
            child.append(0.0)
            t0 = clock()
            try:
                return fn(*a, **k)
            finally:
                dt = clock() - t0
                inner = child.pop()
                acc[name] += dt - inner
                calls[name] += 1
                if child:
                    child[-1] += dt
        return timed


class Proxy:
    """An object whose named methods are replaced by wrapped ones; the rest is delegated."""

    def __init__(self, target, **methods) -> None:
        object.__setattr__(self, "_target", target)
        object.__setattr__(self, "_methods", methods)

    def __getattr__(self, name):
        m = object.__getattribute__(self, "_methods")
        return m[name] if name in m else getattr(object.__getattribute__(self, "_target"), name)

    def __setattr__(self, name, value) -> None:
        setattr(object.__getattribute__(self, "_target"), name, value)

    def __call__(self, *a, **k):
        return object.__getattribute__(self, "_methods")["__call__"](*a, **k)


def instrument(st: Stages) -> None:
    """Wrap the stages of every autopilot, plant and sensor suite built from now on."""
    cl = importlib.import_module("auv.batch.closed_loop")
    sim = importlib.import_module("plant_sim.simulate")     # (the package exports a function of that name)

    build_autopilot, build_plant = cl.build_autopilot, cl.build_plant

    def autopilot(sc, log):
        ap = build_autopilot(sc, log)
        if ap.observer is not None:
            ap.observer = Proxy(ap.observer, update=st.wrap("observer", ap.observer.update))
        g = ap.guidance
        ap.guidance = Proxy(g, __call__=st.wrap("guidance", g.__call__))
        ap.ctrl = Proxy(ap.ctrl, step=st.wrap("law", ap.ctrl.step), applied=st.wrap("law", ap.ctrl.applied))
        act = ap.actuation
        methods = dict(command=st.wrap("allocation", act.command), applied=st.wrap("lag", act.applied))
        if hasattr(act, "actuate"):     # one call: the lag is in "allocation" (and "lag" is 0)
            methods["actuate"] = st.wrap("allocation", act.actuate)
        ap.actuation = Proxy(act, **methods)
        lg = ap.log
        ap.log = Proxy(lg, **{m: st.wrap("log row", getattr(lg, m))
                              for m in ("append", "append_row", "row") if hasattr(lg, m)})
        ap.step = st.wrap("autopilot (own)", ap.step)
        ap.feed = st.wrap("autopilot (own)", ap.feed)
        return ap

    def plant(sc):
        p = build_plant(sc)
        for m in ("step", "step_many", "advance"):
            if hasattr(p, m):
                setattr(p, m, st.wrap("plant", getattr(p, m)))
        return p

    cl.build_autopilot, cl.build_plant = autopilot, plant
    sim.SensorSuite.poll = st.wrap("sensor release", sim.SensorSuite.poll)
    from plant_sim.plant import Plant
    if isinstance(getattr(Plant, "state", None), property):
        Plant.state = property(st.wrap("plant", Plant.state.fget))


def wrapper_cost(n: int = 20000) -> float:
    """s per wrapped call, beyond the call itself (min of 5)."""
    st = Stages()
    f = lambda: None                         # noqa: E731
    w = st.wrap("loop rest", f)
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            w()
        t1 = time.perf_counter()
        for _ in range(n):
            f()
        t2 = time.perf_counter()
        best = min(best, ((t1 - t0) - (t2 - t1)) / n)
    return best


def measure(root: Path, scenario: str, duration: float, observer: bool) -> dict:
    if root != HERE:
        sys.path.insert(0, str(root))
    from auv.batch.closed_loop import run_closed_loop
    from auv.scenario import load_scenario
    import autopilot.core as core
    assert Path(core.__file__).resolve().is_relative_to(root), core.__file__
    over = dict(OBSERVER) if observer else {}
    sc = load_scenario(root / scenario, over)
    run_closed_loop(sc, duration=2.0)                     # numba caches, first-call costs
    c0, w0 = time.process_time(), time.perf_counter()
    res = run_closed_loop(sc, duration=duration)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    ticks = len(res.log["t"])
    st = Stages()
    instrument(st)
    w0 = time.perf_counter()
    res_i = run_closed_loop(sc, duration=duration)
    wall_i = time.perf_counter() - w0
    assert len(res_i.log["t"]) == ticks
    st.acc["loop rest"] = wall_i - sum(v for k, v in st.acc.items() if k != "loop rest")
    n_wrapped = sum(v for k, v in st.calls.items())
    return {"root": str(root), "scenario": scenario, "duration": duration, "ticks": ticks,
            "plant_steps": int(round(duration / sc.dt)), "wall_s": wall, "cpu_s": cpu,
            "rtf": duration / wall, "us_per_tick": 1e6 * wall / ticks,
            "cpu_us_per_tick": 1e6 * cpu / ticks,
            "instrumented_wall_s": wall_i,
            "stages_us": {k: 1e6 * v / ticks for k, v in st.acc.items()},
            "calls_per_tick": {k: v / ticks for k, v in st.calls.items()},
            "wrapper_us_per_tick": 1e6 * wrapper_cost() * n_wrapped / ticks,
            "parts_us": parts(root)}


def per_call(f, n: int = 2000, repeat: int = 5) -> float:
    """µs of CPU per call of f (min over ``repeat`` batches of n calls)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(n):
            f()
        best = min(best, time.process_time() - t0)
    return 1e6 * best / n


def parts(root: Path) -> dict[str, float]:
    """µs per call of the autopilot object's own pieces and the sensor models (the same calls
    in any tree of the stack since 11cca40)."""
    import numpy as np
    from autopilot.core import Actuation, MemoryLog, ThrusterLag
    from autopilot.allocation import PriorityAllocator
    from sensors.config import build_sensors, load_sensor_config
    from auv.vehicle.messages import DepthSample, InsSample, PlantState
    from auv.vehicle.model import VehicleModel, load_vehicle
    thr = VehicleModel(load_vehicle(root / "configs/vehicles/mares.yaml")).params.thrusters
    rng = np.random.default_rng(1)
    out = {}
    sens = build_sensors(load_sensor_config(root / "configs/sensors/default.yaml"), 6)
    ins, depth = sens["ins"], sens["depth"]
    k = [0]

    def truth():
        k[0] += 1
        t = 0.02 * k[0]
        return PlantState(t=t, position=np.array([t, 2.0, 5.0]), quaternion=np.array([1.0, 0, 0, 0]),
                          euler=np.array([0.01, 0.02, 0.3]), nu=np.array([1.0, 0, 0.1, 0, 0, 0.02]),
                          thrust=np.zeros(4), tau=np.zeros(6), b=np.zeros(6))
    states = [truth() for _ in range(12000)]
    it = iter(states)
    out["Ins.measure"] = per_call(lambda: ins.measure(next(it)), n=2000)
    it2 = iter(states)
    out["Ins.poll (a sample due)"] = per_call(lambda: ins.poll(next(it2)), n=2000)
    st = states[-1]
    out["DepthSensor.poll (nothing due)"] = per_call(lambda: depth.poll(st))
    e = np.array([0.01, 0.02, 0.3])
    out["InsSample(...)"] = per_call(lambda: InsSample(t_meas=1.0, t_avail=1.0, euler=e, omega=e,
                                                        velocity=e, position_dr=e))
    out["DepthSample(...)"] = per_call(lambda: DepthSample(t_meas=1.0, t_avail=1.0, depth=2.0))
    q, n6 = np.array([1.0, 0, 0, 0]), np.zeros(6)
    out["PlantState(...)"] = per_call(lambda: PlantState(t=1.0, position=e, quaternion=q, euler=e,
                                                          nu=n6, thrust=q, tau=n6, b=n6))
    lag = ThrusterLag(thr, 0.02)
    us = [rng.uniform(-60, 60, thr.n) for _ in range(64)]
    j = [0]

    def nxt():
        j[0] = (j[0] + 1) % 64
        return us[j[0]]
    out["ThrusterLag.step"] = per_call(lambda: lag.step(nxt()))
    act = Actuation(thr, False, PriorityAllocator(thr, [0, 2, 4, 5]))
    taus = [rng.normal(0, 30, 6) for _ in range(64)]
    out["Actuation.command (with allocation)"] = per_call(lambda: act.command(taus[j[0] % 64]))
    out["Actuation.applied (lag)"] = per_call(lambda: act.applied(us[j[0] % 64], lag))
    if hasattr(act, "actuate"):
        out["Actuation.actuate (allocation + lag)"] = per_call(lambda: act.actuate(taus[j[0] % 64], lag))
    rows = [dict(est_eta=rng.normal(size=6), est_nu=rng.normal(size=6), fixes_accepted=1,
                 fixes_rejected=0, t=0.02 * i, eta_d=rng.normal(size=6), ref_eta=rng.normal(size=6),
                 tau_cmd=rng.normal(size=6), u_cmd=rng.normal(size=4), tau_obs=rng.normal(size=6),
                 H_s=1.0) for i in range(4000)]

    def log_rows():
        log = MemoryLog()
        for r in rows:
            log.append(**r)
        log.arrays()
    out["MemoryLog: append(**row) + arrays(), per row"] = per_call(log_rows, n=1) / len(rows)
    return out


def print_tables(results: list[dict]) -> None:
    from rich.console import Console
    from rich.table import Table
    con = Console(width=160)
    first = results[0]
    t = Table(title=f"{first['scenario']} + fused observer, {first['duration']:g} s simulated, "
                    f"{first['ticks']} control ticks: µs per tick (instrumented run)")
    t.add_column("stage")
    for r in results:
        t.add_column(f"{Path(r['root']).name}\nµs", justify="right")
        t.add_column("%", justify="right")
        t.add_column("≈ CPU µs", justify="right")
    if len(results) > 1:
        t.add_column(f"ratio\n{Path(results[1]['root']).name} / {Path(first['root']).name}", justify="right")
    for k in STAGES:
        row = [k]
        for r in results:
            v = r["stages_us"][k]
            share = v / sum(r["stages_us"].values())
            row += [f"{v:.1f}", f"{100 * share:.1f}", f"{share * r['cpu_us_per_tick']:.0f}"]
        if len(results) > 1:
            a, b = first["stages_us"][k], results[1]["stages_us"][k]
            row.append(f"{b / a:.2f}x" if a > 0 else "-")
        t.add_row(*row)
    row = ["total (instrumented)"]
    for r in results:
        row += [f"{sum(r['stages_us'].values()):.1f}", "100", f"{r['cpu_us_per_tick']:.0f}"]
    if len(results) > 1:
        row.append(f"{sum(results[1]['stages_us'].values()) / sum(first['stages_us'].values()):.2f}x")
    t.add_row(*row, style="bold")
    con.print(t)
    s = Table(title="plain run (not instrumented)")
    for col in ("tree", "wall s", "CPU s", "wall µs/tick", "CPU µs/tick", "real-time factor (wall)",
                "(CPU)", "wrappers µs/tick", "CPU vs first"):
        s.add_column(col, justify="right" if col != "tree" else "left")
    for r in results:
        s.add_row(r["root"], f"{r['wall_s']:.2f}", f"{r['cpu_s']:.2f}", f"{r['us_per_tick']:.0f}",
                  f"{r['cpu_us_per_tick']:.0f}", f"{r['rtf']:.1f}x", f"{r['duration'] / r['cpu_s']:.1f}x",
                  f"{r['wrapper_us_per_tick']:.1f}", f"{r['cpu_s'] / first['cpu_s']:.2f}x")
    con.print(s)
    p = Table(title="pieces, µs of CPU per call (min of 5)")
    p.add_column("call")
    for r in results:
        p.add_column(Path(r["root"]).name, justify="right")
    if len(results) > 1:
        p.add_column(f"{Path(results[1]['root']).name} / {Path(first['root']).name}", justify="right")
    for k, v in first["parts_us"].items():
        row = [k] + [f"{r['parts_us'][k]:.2f}" for r in results]
        if len(results) > 1:
            row.append(f"{results[1]['parts_us'][k] / v:.2f}x")
        p.add_row(*row)
    con.print(p)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=800.0, help="s simulated (default 800)")
    ap.add_argument("--scenario", default="configs/scenarios/ch5_spiral.yaml",
                    help="scenario, relative to the tree's root")
    ap.add_argument("--no-observer", action="store_true", help="the scenario as it is (no sensors added)")
    ap.add_argument("--root", type=Path, default=HERE, help="root of the checkout to measure")
    ap.add_argument("--compare", type=Path, nargs="+", default=[], metavar="ROOT",
                    help="also measure these checkouts (each in its own process)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON line")
    args = ap.parse_args()
    root = args.root.resolve()
    if args.compare:
        results = []
        for r in [root, *args.compare]:
            cmd = [sys.executable, __file__, "--json", "--root", str(Path(r).resolve()),
                   "--duration", str(args.duration), "--scenario", args.scenario]
            if args.no_observer:
                cmd.append("--no-observer")
            out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=os.environ)
            results.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print_tables(results)
        return
    r = measure(root, args.scenario, args.duration, not args.no_observer)
    if args.json:
        print(json.dumps(r))
    else:
        print_tables([r])


if __name__ == "__main__":
    main()
