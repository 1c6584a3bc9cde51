"""``auv run SCENARIO_OR_MISSION``: the whole stack, as a user runs it.

Starts the plant, the autopilot (serving MAVLink on a loopback UDP port) and the ground
station as separate processes; the ground station uploads the mission over MAVLink, arms,
starts it, follows it to the end, disarms and records ``--linger`` s more; the plant and the
autopilot are stopped as soon as it says its recording is over (while it draws its plots),
and the metrics, plots and the tlog are written to ``runs/<name>-run/`` (the ground station's
own files in ``ground/`` below it).

- A scripted mission (``configs/missions/*.yaml``, it names its scenario) is flown as it is,
  its plant events are applied by the plant process and its GCS events by the ground station.
- A scenario is flown as a mission too: its reference path is sampled into waypoints (every
  ``--spacing`` m along the path, at the reference's cruise speed), written as a QGC WPL file.
Every child is stopped by PID on success, failure, timeout and Ctrl-C.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from auv.vehicle.config import ConfigError, load_yaml
from auv.vehicle.geo import ned_to_geodetic
from autopilot.guidance.factory import FORM_DEFAULT
from auv.vehicle.mission import (DO_CHANGE_SPEED, FRAME_GLOBAL_RELATIVE_ALT, NAV_LOITER_TIME, NAV_WAYPOINT,
                             DEFAULT_ORIGIN, MissionItem, Origin)

from auv.batch.check import check_scenario

from auv.record.live import add_live_args, live_args

from .common import CLOCKS, add_spin_arg, check_hil_scenario, speedup_error, spin_error, spin_flags
from .launcher import DEFAULT_OBSERVER, Children, _raise_interrupt, collect, free_port

if TYPE_CHECKING:
    from auv.scenario import Scenario


def free_udp_port() -> int:
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def path_items(sc, origin: Origin, spacing: float) -> list[MissionItem]:
    """The scenario's reference path as mission items (home first, then a speed change, then a
    waypoint every ``spacing`` m of path), for a vehicle that flies missions."""
    from autopilot.guidance.factory import build_reference
    traj = build_reference(sc.reference)
    speed = sc.reference.speed
    ts = np.linspace(0.0, sc.duration, int(sc.duration * 10) + 1)
    P = np.array([traj(t).eta[:3] for t in ts])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    picks = np.searchsorted(s, np.arange(spacing, s[-1] + 1e-9, spacing))
    pts = P[np.unique(np.clip(picks, 0, len(P) - 1))]
    items = [MissionItem(0, NAV_WAYPOINT, frame=0, lat=origin.lat, lon=origin.lon, alt=origin.alt),
             MissionItem(1, DO_CHANGE_SPEED, frame=2, param1=1.0, param2=speed, param3=-1.0)]
    for n, e, d in pts:
        lat, lon, alt = ned_to_geodetic(float(n), float(e), float(d), origin)
        items.append(MissionItem(len(items), NAV_WAYPOINT, frame=FRAME_GLOBAL_RELATIVE_ALT,
                                 param2=2.0, lat=float(lat), lon=float(lon), alt=float(alt)))
    return items


FIELD_SCENARIO = Path(__file__).resolve().parents[2] / "configs" / "scenarios" / "field.yaml"
PLAN_SUFFIXES = (".plan", ".waypoints", ".txt")
SURFACE_START = {"initial": {"position": [0.0, 0.0, 0.0]}}      # afloat at home (the origin)


@dataclass(frozen=True)
class RunPlan:
    """What ``auv run`` flies, resolved once from the command line (see ``resolve``)."""
    name: str
    scenario: "Scenario"
    scenario_path: Path
    overrides: dict              # merged into the scenario by every process
    mission_file: Path           # what the ground station uploads
    origin: Origin
    plant_mission: Path | None   # a scripted mission's plant events


def _law_defaults(sc_path: Path, form: str | None) -> dict:
    """The underactuated law flies its bounded form unless asked otherwise (``--form``, a
    mission's ``controller:`` or ``--set``, which are merged after this)."""
    from auv.scenario import load_scenario
    sc = load_scenario(sc_path)
    if sc.controller is None or sc.controller.type != "underactuated_pch":
        return {}
    return {"controller": {"form": form or FORM_DEFAULT}}


def _plan_duration(items: list[MissionItem], origin: Origin) -> float:
    """s of simulated time a mission file is given: its path (from home, and back) at its
    slowest speed, x 1.5, plus its loiters and 300 s (dive, surfacing, margin)."""
    from auv.scenario.missions import items_to_ned
    ned = items_to_ned(items, origin)
    pts = np.vstack([[0.0, 0.0, 0.0], ned[~np.isnan(ned[:, 0])], [0.0, 0.0, 0.0]])
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    speeds = [it.param2 for it in items if it.command == DO_CHANGE_SPEED and it.param2 > 0]
    loiter = sum(max(it.param1, 0.0) for it in items if it.command == NAV_LOITER_TIME)
    return 1.5 * length / min([1.0, *speeds]) + loiter + 300.0


def resolve(target: Path, spacing: float, out: Path, observer: str | None,
            scenario: Path | None = None, form: str | None = None,
            overrides: dict | None = None) -> RunPlan:
    """The run of a target: a scripted mission (.yaml naming its scenario), a mission file
    (.plan or .waypoints: flown on ``scenario``, default configs/scenarios/field.yaml, with the
    origin at the file's home), or a scenario (its reference path sampled into waypoints).
    Every mission launches afloat at its home."""
    from auv.scenario import load_scenario, merge
    if not target.is_file():
        raise ConfigError(f"{target}: file not found")
    over: dict = {}
    plant_mission = None
    if target.suffix.lower() in PLAN_SUFFIXES:                    # a ground station's file
        from auv.scenario.missions import read_plan, read_qgc_wpl, strip_home
        items = (read_plan if target.suffix.lower() == ".plan" else read_qgc_wpl)(target)
        home, rest = strip_home(items)
        if home is None or not rest:
            raise ConfigError(f"{target.name}: the mission has no items")
        origin = Origin(float(home.lat), float(home.lon), 0.0)
        sc_path = (scenario or FIELD_SCENARIO).resolve()
        name, ground_mission = target.stem, target
        over = {"duration": _plan_duration(rest, origin), "t_metrics_end": None}
    elif "scenario" in load_yaml(target):                         # a scripted mission
        from auv.scenario.missions import load_mission
        m = load_mission(target)
        if m.trajectory is not None:
            raise ConfigError(f"{target.name}: trajectory missions are flown with `auv hil` "
                              "(a MAVLink mission is a list of waypoints)")
        if scenario is not None:
            raise ConfigError(f"{target.name}: a scripted mission names its scenario; --scenario "
                              "is for .plan and .waypoints files")
        if m.duration is not None:
            over["duration"] = m.duration
        sc_path, origin, ground_mission, plant_mission, name = m.scenario, m.origin, target, target, m.name
        over = merge(over, m.laws)
    else:                                                          # a scenario
        sc_path, origin, ground_mission, name = target, DEFAULT_ORIGIN, None, target.stem
    law = _law_defaults(sc_path, form)
    over = merge(merge(law, over), SURFACE_START)
    if form is not None:                      # --form wins over the mission's own law
        over = merge(over, law)
    over = merge(over, overrides or {})
    sc = load_scenario(sc_path, over)
    if sc.observer is None or sc.sensors is None or observer:
        over = merge({**DEFAULT_OBSERVER, "observer": {**DEFAULT_OBSERVER["observer"],
                                                       "type": observer or "fused"}}, over)
        if observer:
            over = merge(over, {"observer": {"type": observer}})
        sc = load_scenario(sc_path, over)
    check_hil_scenario(sc)
    check_scenario(sc)
    if ground_mission is None:
        from auv.scenario.missions import write_qgc_wpl
        out.mkdir(parents=True, exist_ok=True)
        ground_mission = out / "mission.waypoints"
        write_qgc_wpl(ground_mission, path_items(sc, origin, spacing))
        # the vehicle flies the path as a mission from wherever it starts: give the plant time
        # (the run ends when the mission does); the reference path itself is not used
        over = merge(over, {"duration": 2 * sc.duration + 300.0, "t_metrics_end": None})
        if sc.reference.t_ramp is not None:
            over = merge(over, {"reference": {"path_duration": sc.duration}})
        sc = load_scenario(sc_path, over)
        check_hil_scenario(sc)
        check_scenario(sc)
    return RunPlan(name, sc, sc_path, over, ground_mission, origin, plant_mission)


def check_endpoints(urls: list[str], allow_remote: bool) -> None:
    """Each ``--gcs`` URL is udpout:/udpin:/tcp: HOST:PORT; HOST must be loopback unless
    ``allow_remote``."""
    from auv.loopback import is_loopback_host
    for url in urls:
        kind, _, rest = url.partition(":")
        host, _, port = rest.rpartition(":")
        if kind not in ("udpout", "udpin", "udp", "tcp", "tcpin") or not port.isdigit() or not host:
            raise ConfigError(f"--gcs {url}: expected udpout:HOST:PORT (e.g. udpout:127.0.0.1:14550)")
        if allow_remote:
            continue
        if not is_loopback_host(host):
            raise ConfigError(f"--gcs {url}: {host} is not a loopback address "
                              "(--allow-remote sends MAVLink off this machine)")


def _recording_done(log: Path) -> bool:
    """Whether the ground station said its recording is over (``ground.cli.RECORDING_DONE``)."""
    from ground.cli import RECORDING_DONE
    try:
        with open(log, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 4096))
            return RECORDING_DONE.encode() in f.read()
    except OSError:
        return False


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="auv run", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("target", type=Path, help="a mission file (QGroundControl .plan, QGC WPL "
                    ".waypoints, or a scripted mission configs/missions/*.yaml) or a scenario")
    ap.add_argument("--scenario", type=Path, default=None,
                    help="vehicle, sensors, current and laws for a .plan / .waypoints file "
                         "(default configs/scenarios/field.yaml)")
    ap.add_argument("--form", choices=("bounded", "thesis"), default=None,
                    help="form of the underactuated PCH law (default bounded; thesis: eq 5.15 as printed)")
    ap.add_argument("--transport", choices=("zenoh", "can"), default="zenoh")
    ap.add_argument("--clock", choices=CLOCKS, default="lockstep",
                    help="lockstep (default: as fast as the processes go) or realtime")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default runs/<name>-run)")
    ap.add_argument("--observer", choices=("fused", "pch", "lyapunov", "ekf"), default=None,
                    help="observer to run (default: the scenario's, else fused)")
    ap.add_argument("--spacing", type=float, default=10.0,
                    help="m between the waypoints sampled from a scenario's path (default 10)")
    ap.add_argument("--gcs", action="append", default=[], metavar="URL",
                    help="also send the vehicle's MAVLink to this ground station, e.g. "
                         "udpout:127.0.0.1:14550 for QGroundControl or MAVProxy (repeatable); it "
                         "can watch and command while the built-in station flies")
    ap.add_argument("--allow-remote", action="store_true",
                    help="allow --gcs addresses that are not loopback")
    ap.add_argument("--linger", type=float, default=None,
                    help="s of vehicle time the run goes on after the disarm (default 60 in "
                         "lockstep, 10 in realtime)")
    ap.add_argument("--set", dest="overrides", default="{}",
                    help='JSON object merged into the scenario, e.g. \'{"controller": {"q_pos": 4}}\'')
    ap.add_argument("--timeout", type=float, default=None, help="wall-clock bound, s")
    ap.add_argument("--key", type=Path, default=None, help="MAVLink 2 signing key file")
    ap.add_argument("--speedup", type=float, default=None, metavar="X",
                    help="lockstep: at most X times real time once the mission has started "
                         "(e.g. 1 or 5 to watch it in a ground station; default: as fast as the "
                         "processes go)")
    add_spin_arg(ap)
    add_live_args(ap)
    args = ap.parse_args(argv)
    from rich.console import Console
    from rich.markup import escape
    con = Console()
    try:
        user = json.loads(args.overrides)
        if not isinstance(user, dict):
            raise ValueError("--set: expected a JSON object")
        check_endpoints(args.gcs, args.allow_remote)
        if (msg := speedup_error(args.speedup, args.clock)) is not None:
            raise ValueError(f"--speedup {msg}")
        if (msg := spin_error(args.spin_us)) is not None:
            raise ValueError(f"--spin-us {msg}")
        live = live_args(args)                       # --foxglove: loopback only, checked here
        plan = resolve(args.target, args.spacing, args.out or Path("runs") / f"{args.target.stem}-run",
                       args.observer, args.scenario, args.form, user)
    except (ConfigError, ValueError) as exc:
        con.print(f"[red]error:[/red] {escape(str(exc))}", soft_wrap=True)   # one line
        return 2
    sc, name = plan.scenario, plan.name
    out = args.out or Path("runs") / f"{args.target.stem}-run"
    out.mkdir(parents=True, exist_ok=True)
    linger = args.linger if args.linger is not None else (60.0 if args.clock == "lockstep" else 10.0)
    wall_bound = args.timeout or (sc.duration * 1.5 + 300 if args.clock == "realtime"
                                  else sc.duration / (args.speedup or 1.0) + 300)
    port = free_udp_port()
    origin = plan.origin
    org = f"{origin.lat},{origin.lon},{origin.alt}"
    common = [str(plan.scenario_path), "--transport", args.transport, "--clock", args.clock,
              "--out", str(out), "--overrides", json.dumps(plan.overrides)]
    kids = Children()
    server = None
    prev = {s: signal.signal(s, _raise_interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    rc_ground = None
    t0 = time.perf_counter()
    form = sc.controller.config.form if sc.controller.type == "underactuated_pch" else ""
    con.print(f"[bold]{name}[/bold]: plant + autopilot ({sc.controller.type}"
              f"{f', {form} form' if form else ''}, {sc.observer.type} observer) over "
              f"{args.transport}, {args.clock} clock, ground station over MAVLink"
              f"{''.join(f' + {g}' for g in args.gcs)} -> {out}/")
    if live:
        con.print(f"live Foxglove view on ws://{args.foxglove_host}:{args.foxglove} "
                  "(layout: configs/foxglove/auv.json)")
    try:
        if args.transport == "zenoh":
            common += ["--endpoint", f"tcp/127.0.0.1:{free_port()}"]
        else:
            from auv.bus.can_transport import LoopbackCanServer
            server = LoopbackCanServer(timeout=15.0, log_path=str(out / "can_server.log"))
            common += ["--can-interface", "remote", "--can-channel", server.url]
        py = [sys.executable, "-m"]
        plant_extra = ["--mission", str(plan.plant_mission)] if plan.plant_mission is not None else []
        if args.speedup is not None:
            plant_extra += ["--speedup", f"{args.speedup!r}"]
        spin = spin_flags(args.spin_us)                  # both processes' waits
        plant_extra += spin
        kids.start("plant", py + ["plant_sim", *common, *plant_extra], out / "plant.log")
        key = ["--mavlink-key", str(args.key)] if args.key else []
        links = [a for g in args.gcs for a in ("--mavlink", g)]
        remote = ["--allow-remote"] if args.allow_remote else []
        hold = ["--prelaunch-realtime"] if args.clock == "lockstep" else []
        kids.start("autopilot", py + ["autopilot", *common, "--mavlink", f"udpin:127.0.0.1:{port}",
                                      *links, *remote, "--origin", org, *key, *live, *hold, *spin],
                   out / "autopilot.log")
        gkey = ["--key", str(args.key)] if args.key else []
        kids.start("ground", py + ["ground", "--connect", f"udpout:127.0.0.1:{port}", "--mission",
                                   str(plan.mission_file), "--origin", org, "--arm", "--start",
                                   "--until-complete", "--disarm", "--linger", f"{linger:g}",
                                   "--name", name, "--timeout", str(wall_bound),
                                   "--connect-timeout", "180", "--out", str(out / "ground"),
                                   "--quiet", *gkey], out / "ground.log")
        deadline = time.monotonic() + wall_bound + 60
        sim_stopped = False
        while time.monotonic() < deadline:
            rc_ground = kids.procs["ground"].poll()
            if rc_ground is not None:
                break
            if not sim_stopped and _recording_done(out / "ground.log"):
                # the station has recorded all it will; its plots take a while, and the
                # simulation need not run on meanwhile (the run ends where the record does)
                kids.stop_all(names=("plant", "autopilot"))
                sim_stopped = True
                continue
            if sim_stopped:
                time.sleep(0.2)
                continue
            for n in ("plant", "autopilot"):
                rc = kids.procs[n].poll()
                if rc not in (None, 0):
                    con.print(f"[red]{n} failed (exit {rc})[/red]; see {out}/{n}.log")
                    raise KeyboardInterrupt
            time.sleep(0.2)
    except KeyboardInterrupt:
        con.print("stopping the processes")
    finally:
        kids.stop_all()
        if server is not None:
            server.stop()
        for sig, h in prev.items():
            signal.signal(sig, h)
    wall = time.perf_counter() - t0
    tail = (out / "ground.log").read_text().strip().splitlines()[-3:] if (out / "ground.log").exists() else []
    for line in tail:
        con.print(f"  ground: {line}")
    try:
        got = collect(sc, out)
    except (FileNotFoundError, KeyError, ValueError) as exc:
        con.print(f"[red]no metrics[/red] ({exc})")
        return 1
    m = got["metrics"]
    from auv.batch.plots import plot_closed_loop
    plot_closed_loop(got["result"], out, name)
    con.print(f"mission {'completed' if rc_ground == 0 else 'FAILED'} in {wall:.0f} s wall "
              f"({m['sim_time_s']:.0f} s simulated); tracking RMS {m['rms_pos_error_m']:.2f} m, "
              f"estimate horizontal RMS {m.get('est_rms_horiz_error_m', float('nan')):.2f} m, "
              f"final depth {m.get('final_depth_m', float('nan')):.2f} m; "
              f"wrote {out}/ (metrics.json, closed_loop.png, ground/ground.tlog, ground/*.png)")
    return 0 if rc_ground == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
