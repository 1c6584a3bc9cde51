"""``auv hil SCENARIO``: plant and autopilot as separate OS processes over zenoh or CAN frames.

Starts the CAN server when the transport is CAN (python-can-remote on 127.0.0.1), then the
plant (it listens) and the autopilot (it connects), waits for both, and writes the same
``metrics.json``, histories and plots as ``auv sim`` from their logs, plus both processes'
statistics. Every child is stopped by PID on success, error, timeout and Ctrl-C; a child
that fails makes the launch fail (non-zero exit).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path


from auv.vehicle.config import ConfigError

from auv.batch.check import check_scenario

from auv.record.live import LiveViewError, add_live_args, live_args

from .common import CLOCKS, add_spin_arg, check_hil_scenario, speedup_error, spin_error, spin_flags

DEFAULT_OBSERVER = {"sensors": "../sensors/default.yaml",
                    "observer": {"type": "fused", "feedback": "estimate"}}


def free_port() -> int:
    """A free TCP port on loopback (bound and released; the child binds it right after)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Children:
    """Owns the child processes: each is stopped by PID, whatever happens."""

    procs: dict[str, subprocess.Popen] = field(default_factory=dict)

    def start(self, name: str, cmd: list[str], log: Path) -> subprocess.Popen:
        f = open(log, "w")
        p = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             start_new_session=True)      # Ctrl-C reaches us, we stop them
        f.close()
        self.procs[name] = p
        return p

    def stop_all(self, grace: float = 5.0, names: tuple[str, ...] | None = None) -> None:
        """SIGTERM, then SIGKILL after ``grace`` s; a second Ctrl-C cannot interrupt it.
        ``names``: only those children (default all)."""
        old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            self._stop_all(grace, names)
        finally:
            for s, h in old.items():
                signal.signal(s, h)

    def _stop_all(self, grace: float, names: tuple[str, ...] | None = None) -> None:
        procs = [p for n, p in self.procs.items() if names is None or n in names]
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace
        for p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def launch(scenario: Path, out: Path, transport: str = "zenoh", clock: str = "lockstep",
           overrides: dict | None = None, timeout: float = 600.0, rate: float | None = None,
           extra_plant: list[str] | None = None, extra_autopilot: list[str] | None = None,
           echo=print, endpoint: str | None = None, can_port: int | None = None) -> dict:
    """Run the process stack; returns the exit codes {"plant": rc, "autopilot": rc, ...}.

    ``endpoint`` (zenoh) defaults to a free loopback port; ``can_port`` names a CAN server
    already running on 127.0.0.1 (default: start one)."""
    out.mkdir(parents=True, exist_ok=True)
    ov = json.dumps(overrides or {})
    common = [str(scenario), "--transport", transport, "--clock", clock, "--out", str(out),
              "--overrides", ov]
    if transport == "zenoh":
        common += ["--endpoint", endpoint or f"tcp/127.0.0.1:{free_port()}"]
    kids = Children()
    rcs: dict[str, int | None] = {}
    server = None
    # Ctrl-C and SIGTERM stop the children; SIGINT is set explicitly because a process
    # started from a non-interactive shell in the background inherits it ignored
    prev = {s: signal.signal(s, _raise_interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if transport == "can":
            url = f"ws://127.0.0.1:{can_port}/" if can_port else None
            if url is None:
                from auv.bus.can_transport import LoopbackCanServer
                server = LoopbackCanServer(timeout=15.0, log_path=str(out / "can_server.log"))
                url = server.url
            common += ["--can-interface", "remote", "--can-channel", url]
        py = [sys.executable, "-m"]
        kids.start("plant", py + ["plant_sim", *common, *(extra_plant or [])], out / "plant.log")
        kids.start("autopilot", py + ["autopilot", *common, *(["--rate", str(rate)] if rate else []),
                                      *(extra_autopilot or [])], out / "autopilot.log")
        echo(f"started plant (pid {kids.procs['plant'].pid}) and autopilot "
             f"(pid {kids.procs['autopilot'].pid}) over {transport}, {clock} clock")
        deadline = time.monotonic() + timeout
        while True:
            states = {n: kids.procs[n].poll() for n in ("plant", "autopilot")}
            if all(rc is not None for rc in states.values()):
                break
            failed = [n for n, rc in states.items() if rc not in (None, 0)]
            if failed:
                echo(f"{', '.join(failed)} failed (exit {states[failed[0]]}); stopping the others")
                break
            if states["plant"] == 0:                 # run over: the autopilot has a few s to finish
                deadline = min(deadline, time.monotonic() + 10.0)
            if time.monotonic() > deadline:
                echo(f"timeout after {timeout:g} s; stopping the processes")
                break
            time.sleep(0.05)
    except KeyboardInterrupt:
        echo("interrupted; stopping the processes")
        rcs["interrupted"] = 1
    finally:
        kids.stop_all()
        if server is not None:
            rcs["can_server"] = server.stop()
        for sig, h in prev.items():
            signal.signal(sig, h)
        for n, p in kids.procs.items():
            rcs[n] = p.returncode
    return rcs


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def collect(sc, out: Path) -> dict:
    """metrics.json, histories and plots from the processes' logs (as ``auv sim`` writes)."""
    from auv.batch.closed_loop import ClosedLoopResult
    from auv.batch.files import save_histories
    from auv.batch.metrics import closed_loop_metrics
    from auv.batch.run import build_plant
    from plant_sim.simulate import result_from_history

    from .log import read_log
    from .mcap_log import FILES, history_from_mcap, read_folder

    if all((out / f).is_file() for f in FILES.values()):    # the processes' MCAP logs
        sim, log = history_from_mcap(sc, read_folder(out))
    else:                                                    # run with --no-mcap: the npz chunks
        pl = read_log(out, "plant")
        sim = result_from_history(build_plant(sc), pl["t"], pl["x"], pl["u"], pl["b"])
        log = read_log(out, "autopilot")
    ps = json.loads((out / "plant_stats.json").read_text())
    ast = json.loads((out / "autopilot_stats.json").read_text())
    sim.wall_time_s = ps["wall_time_s"]
    c = ast["counters"]
    res = ClosedLoopResult(sim=sim, log=log, faults=ast["faults"], last_fault=ast["last_fault"],
                           rejected_fixes=c.get("rejected_fixes", 0),
                           rejected_samples=c.get("rejected_samples", 0), counters=c)
    m = closed_loop_metrics(sc, res)
    m["hil"] = {"plant": ps, "autopilot": ast}
    (out / "metrics.json").write_text(json.dumps(m, indent=2, default=float))
    save_histories(out, sim, log)
    return {"metrics": m, "result": res}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="auv hil", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", type=Path)
    ap.add_argument("--transport", choices=("zenoh", "can"), default="zenoh")
    ap.add_argument("--clock", choices=CLOCKS, default="lockstep")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default runs/<name>-hil)")
    ap.add_argument("--duration", type=float, default=None, help="override the duration (s)")
    ap.add_argument("--rate", type=float, default=None, help="autopilot rate, Hz (realtime)")
    ap.add_argument("--observer", choices=("fused", "pch", "lyapunov", "ekf"), default=None,
                    help="for a scenario without sensors/observer: add the default sensors and "
                         "this observer (the processes only run output feedback)")
    ap.add_argument("--timeout", type=float, default=None,
                    help="s of wall time before everything is stopped (default: duration x 3 + 120 "
                         "in realtime, duration + 300 in lockstep)")
    ap.add_argument("--set", dest="overrides", default="{}",
                    help='JSON object merged into the scenario, e.g. \'{"reference": {"t_ramp": 5}}\'')
    ap.add_argument("--form", choices=("bounded", "thesis", "scenario"), default="bounded",
                    help="form of the underactuated PCH law (default bounded, the saturation-aware "
                         "form; thesis: eq 5.15 as printed; scenario: what the scenario file says)")
    ap.add_argument("--speedup", type=float, default=None, metavar="X",
                    help="lockstep: at most X times real time (default: as fast as the processes go)")
    ap.add_argument("--no-plots", action="store_true")
    add_spin_arg(ap)
    add_live_args(ap)
    args = ap.parse_args(argv)
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from auv.scenario import load_scenario
    con = Console(stderr=False)
    try:
        live = live_args(args)                       # --foxglove: checked before anything starts
        over = json.loads(args.overrides)
        if not isinstance(over, dict):
            raise ValueError("expected a JSON object")
    except LiveViewError as exc:
        con.print(f"[red]error:[/red] {escape(str(exc))}", soft_wrap=True)
        return 2
    except ValueError as exc:
        con.print(f"[red]--set:[/red] {escape(str(exc))}", soft_wrap=True)
        return 2
    if (msg := speedup_error(args.speedup, args.clock)) is not None:
        con.print(f"[red]--speedup:[/red] {msg}", soft_wrap=True)
        return 2
    if (msg := spin_error(args.spin_us)) is not None:
        con.print(f"[red]--spin-us:[/red] {msg}", soft_wrap=True)
        return 2
    if args.observer:
        from auv.scenario import merge
        over = merge({**DEFAULT_OBSERVER, "observer": {**DEFAULT_OBSERVER["observer"],
                                                       "type": args.observer}}, over)
    if args.duration is not None:
        over["duration"] = args.duration
    try:
        if args.form != "scenario" and "form" not in over.get("controller", {}):
            base = load_scenario(args.scenario, over)
            if base.controller is not None and base.controller.type == "underactuated_pch":
                from auv.scenario import merge
                over = merge(over, {"controller": {"form": args.form}})
        sc = load_scenario(args.scenario, over)
        if args.observer and sc.observer is not None and not sc.observer.uses_estimate:
            over["observer"]["feedback"] = "estimate"
            sc = load_scenario(args.scenario, over)
        check_hil_scenario(sc)
        check_scenario(sc)
    except ConfigError as exc:
        con.print(f"[red]config error:[/red] {escape(str(exc))}", soft_wrap=True)   # one line
        return 2
    out = args.out or Path("runs") / f"{sc.name}-hil"
    timeout = args.timeout or (sc.duration * 3 + 120 if args.clock == "realtime"
                               else sc.duration / (args.speedup or 1.0) + 300)
    law = sc.controller.type if sc.controller is not None else "open loop"
    if law == "underactuated_pch":
        law += f" ({sc.controller.config.form} form)"
    con.print(f"[bold]{sc.name}[/bold] as processes: {law}, {args.transport}, {args.clock} clock, "
              f"{sc.duration:g} s -> {out}/")
    if live:
        con.print(f"live Foxglove view on ws://{args.foxglove_host}:{args.foxglove} "
                  "(layout: configs/foxglove/auv.json)")
    t0 = time.perf_counter()
    pace = ["--speedup", f"{args.speedup!r}"] if args.speedup is not None else []
    spin = spin_flags(args.spin_us)
    rcs = launch(args.scenario, out, args.transport, args.clock, over, timeout, args.rate,
                 extra_plant=pace + spin, extra_autopilot=live + spin, echo=con.print)
    wall = time.perf_counter() - t0
    if rcs.get("interrupted") or rcs.get("plant") != 0 or rcs.get("autopilot") != 0:
        con.print(f"[red]process run failed[/red]: {rcs}; see {out}/plant.log and autopilot.log")
        return 1
    got = collect(sc, out)
    m = got["metrics"]
    t = Table(title=f"{sc.name} over {args.transport} ({args.clock})")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    lp = m["hil"]["autopilot"]["loop"]
    rows = [("RMS position error [m]", m["rms_pos_error_m"]), ("max position error [m]", m["max_pos_error_m"]),
            ("est. horizontal RMS [m]", m.get("est_rms_horiz_error_m", float("nan"))),
            ("max roll after settle [rad]", m["max_abs_roll_rad_after_settle"]),
            ("real-time factor", m["sim_time_s"] / wall), ("autopilot rate [Hz]", lp["rate_hz"]),
            ("lateness p99 [ms]", lp["lateness_p99_ms"]), ("overruns", lp["overruns"]),
            ("dropped messages", sum(sum(v for k, v in c.items() if k != "ok")
                                     for c in m["hil"]["autopilot"]["rx"].values()))]
    for k, v in rows:
        t.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    con.print(t)
    if not args.no_plots:
        from auv.batch.plots import plot_closed_loop
        plot_closed_loop(got["result"], out, sc.name)
    con.print(f"wrote {out}/ ({', '.join(sorted(p.name for p in out.iterdir() if not p.name.endswith('.npz') or p.name in ('history.npz', 'control_log.npz')))})")
    return 0 if m["finite"] else 1


if __name__ == "__main__":
    sys.exit(main())
