"""``auv-sim SCENARIO``: run a scenario in-process, print a summary, save histories and plots."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from auv.vehicle.config import ConfigError

from auv.batch.check import load_checked
from auv.batch.files import save_histories


def parse_set(text: str, name: str = "--set") -> dict:
    """The JSON object of a ``--set`` option (merged into the scenario), or a ConfigError."""
    try:
        over = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{name}: not valid JSON ({exc.msg})") from None
    if not isinstance(over, dict):
        raise ConfigError(f"{name}: expected a JSON object, got {text!r}")
    return over


def config_error(exc: ConfigError) -> int:
    """Print a configuration error as the one line it is (no traceback, no wrapping); exit 2."""
    print(f"config error: {exc}", flush=True)
    return 2


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="auv sim", description=__doc__)
    ap.add_argument("scenario", type=Path, help="scenario YAML (configs/scenarios/...)")
    ap.add_argument("--out", type=Path, default=None,
                    help="output folder (default runs/<scenario name>)")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    ap.add_argument("--duration", type=float, default=None, help="override the scenario duration (s)")
    ap.add_argument("--set", dest="overrides", default="{}",
                    help='JSON object merged into the scenario, e.g. \'{"reference": {"t_ramp": 5}}\'')
    ap.add_argument("--mcap-compression", choices=("none", "lz4", "zstd"), default="none",
                    help="chunk compression of run.mcap (default none, as the processes' logs: "
                         "lz4 adds about a fifth to the logging time for files 1.5x smaller)")
    args = ap.parse_args(argv)
    con = Console()
    try:
        over = parse_set(args.overrides)
        if args.duration is not None:
            over["duration"] = args.duration
        sc = load_checked(args.scenario, over)   # validates the whole run
    except ConfigError as exc:
        return config_error(exc)
    from .run import run_scenario, summary

    con.print(f"[bold]{sc.name}[/bold]: {sc.description}")
    closed = sc.controller is not None
    with Progress(TextColumn("simulating"), BarColumn(), TextColumn("{task.completed:.0f}/{task.total:.0f} s"),
                  TimeRemainingColumn(), console=con, transient=True) as prog:
        task = prog.add_task("sim", total=sc.duration)
        tick = lambda t: prog.update(task, completed=t)  # noqa: E731
        if closed:
            from .closed_loop import run_closed_loop
            from .metrics import closed_loop_metrics
            cl = run_closed_loop(sc, progress=tick)
            res = cl.sim
        else:
            res = run_scenario(sc, progress=tick)
    summ = closed_loop_metrics(sc, cl) if closed else summary(sc, res)
    from .report import metrics_table
    con.print(metrics_table(summ, f"{sc.name} summary"))
    out = args.out or Path("runs") / sc.name
    out.mkdir(parents=True, exist_ok=True)
    (out / ("metrics.json" if closed else "summary.json")).write_text(json.dumps(summ, indent=2))
    save_histories(out, res, cl.log if closed else None)
    if closed and cl.faults:
        con.print(f"[yellow]controller faults: {cl.faults} (last: {cl.last_fault})[/yellow]")
    if not args.no_plots:
        from .plots import plot_closed_loop, plot_run
        plot_closed_loop(cl, out, sc.name) if closed else plot_run(res, out, sc.name)
    from .record import record_closed_loop, record_sim, recorder_for     # run.mcap (auv report)
    comp = None if args.mcap_compression == "none" else args.mcap_compression
    rec = recorder_for(sc, out / "run.mcap", "auv sim", compression=comp)
    record_closed_loop(rec, cl) if closed else record_sim(rec, res)
    files = sorted(p.name for p in out.iterdir())
    con.print(f"wrote {out}/ ({', '.join(files)})")
    return 0 if summ["finite"] else 1


if __name__ == "__main__":
    sys.exit(main())
