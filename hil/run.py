"""``auv run SCENARIO_OR_MISSION``: the whole stack, as a user runs it.

Starts the plant, the autopilot (serving MAVLink on a loopback UDP port) and the ground
station as separate processes; the ground station uploads the mission over MAVLink, arms,
starts it and follows it to the end; then the plant and the autopilot are stopped and the
metrics, plots and the tlog are written to ``runs/<name>-run/`` (the ground station's own
files in ``ground/`` below it).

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
from pathlib import Path

import numpy as np

from vehicle.config import ConfigError, load_yaml
from vehicle.geo import ned_to_geodetic
from vehicle.mission import DO_CHANGE_SPEED, NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT, MissionItem, Origin

from .common import CLOCKS, check_hil_scenario
from .launcher import DEFAULT_OBSERVER, Children, _raise_interrupt, collect, free_port

DEFAULT_ORIGIN = Origin(41.1780, -8.5980, 0.0)


def free_udp_port() -> int:
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def path_items(sc, origin: Origin, spacing: float) -> list[MissionItem]:
    """The scenario's reference path as mission items (home first, then a speed change, then a
    waypoint every ``spacing`` m of path), for a vehicle that flies missions."""
    from autopilot.guidance.factory import build_reference
    traj = build_reference(sc.reference, sc.duration)
    speed = float(sc.reference.number("v_max", default=1.0)) if sc.reference.has("v_max") else \
        float(sc.reference.number("speed", default=1.0))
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


def resolve(target: Path, spacing: float, out: Path, observer: str | None):
    """(scenario path, overrides, mission file for the ground, origin, plant mission or None)."""
    from batch.scenario import load_scenario
    data = load_yaml(target)
    over: dict = {}
    if "scenario" in data:                                       # a scripted mission
        from ground.missions import load_mission
        m = load_mission(target)
        if m.trajectory is not None:
            raise ConfigError(f"{target.name}: trajectory missions are flown with `auv hil` "
                              "(a MAVLink mission is a list of waypoints)")
        if m.duration is not None:
            over["duration"] = m.duration
        sc_path, origin, ground_mission, plant_mission = m.scenario, m.origin, target, target
    else:
        sc_path, origin, ground_mission, plant_mission = target, DEFAULT_ORIGIN, None, None
    sc = load_scenario(sc_path, over)
    if sc.observer is None or sc.sensors is None or observer:
        from batch.scenario import merge
        over = merge({**DEFAULT_OBSERVER, "observer": {**DEFAULT_OBSERVER["observer"],
                                                       "type": observer or "fused"}}, over)
        sc = load_scenario(sc_path, over)
    check_hil_scenario(sc)
    if ground_mission is None:
        from batch.scenario import merge
        from ground.missions import write_qgc_wpl
        out.mkdir(parents=True, exist_ok=True)
        ground_mission = out / "mission.waypoints"
        write_qgc_wpl(ground_mission, path_items(sc, origin, spacing))
        # the vehicle flies the path as a mission from wherever it starts: give the plant time
        # (the run ends when the mission does); the reference path itself is not used
        over = merge(over, {"duration": 2 * sc.duration + 300.0, "t_metrics_end": None})
        if sc.reference.has("t_ramp"):
            over = merge(over, {"reference": {"path_duration": sc.duration}})
        sc = load_scenario(sc_path, over)
        check_hil_scenario(sc)
    return sc, sc_path, over, ground_mission, origin, plant_mission


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="auv run", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("target", type=Path, help="a scenario (configs/scenarios) or a scripted "
                                              "mission (configs/missions/*.yaml)")
    ap.add_argument("--transport", choices=("zenoh", "can"), default="zenoh")
    ap.add_argument("--clock", choices=CLOCKS, default="lockstep",
                    help="lockstep (default: as fast as the processes go) or realtime")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default runs/<name>-run)")
    ap.add_argument("--observer", choices=("fused", "pch", "lyapunov", "ekf"), default=None,
                    help="observer to run (default: the scenario's, else fused)")
    ap.add_argument("--spacing", type=float, default=10.0,
                    help="m between the waypoints sampled from a scenario's path (default 10)")
    ap.add_argument("--timeout", type=float, default=None, help="wall-clock bound, s")
    ap.add_argument("--key", type=Path, default=None, help="MAVLink 2 signing key file")
    args = ap.parse_args(argv)
    from rich.console import Console
    from rich.markup import escape
    con = Console()
    name = args.target.stem
    out = args.out or Path("runs") / f"{name}-run"
    try:
        sc, sc_path, over, mission_file, origin, plant_mission = resolve(
            args.target, args.spacing, out, args.observer)
    except (ConfigError, ValueError) as exc:
        con.print(f"[red]error:[/red] {escape(str(exc))}", soft_wrap=True)   # one line
        return 2
    out.mkdir(parents=True, exist_ok=True)
    wall_bound = args.timeout or (sc.duration * 1.5 + 300 if args.clock == "realtime" else sc.duration + 300)
    port = free_udp_port()
    org = f"{origin.lat},{origin.lon},{origin.alt}"
    common = [str(sc_path), "--transport", args.transport, "--clock", args.clock, "--out", str(out),
              "--overrides", json.dumps(over)]
    kids = Children()
    server = None
    prev = {s: signal.signal(s, _raise_interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    rc_ground = None
    t0 = time.perf_counter()
    con.print(f"[bold]{name}[/bold]: plant + autopilot ({sc.controller.string('type')}, "
              f"{sc.observer.string('type')} observer) over {args.transport}, {args.clock} clock, "
              f"ground station over MAVLink -> {out}/")
    try:
        if args.transport == "zenoh":
            common += ["--endpoint", f"tcp/127.0.0.1:{free_port()}"]
        else:
            from bus.can_transport import LoopbackCanServer
            server = LoopbackCanServer(timeout=15.0, log_path=str(out / "can_server.log"))
            common += ["--can-interface", "remote", "--can-channel", server.url]
        py = [sys.executable, "-m"]
        plant_extra = ["--mission", str(plant_mission)] if plant_mission is not None else []
        kids.start("plant", py + ["plant_sim", *common, *plant_extra], out / "plant.log")
        key = ["--mavlink-key", str(args.key)] if args.key else []
        kids.start("autopilot", py + ["autopilot", *common, "--mavlink", f"udpin:127.0.0.1:{port}",
                                      "--origin", org, *key], out / "autopilot.log")
        gkey = ["--key", str(args.key)] if args.key else []
        kids.start("ground", py + ["ground", "--connect", f"udpout:127.0.0.1:{port}", "--mission",
                                   str(mission_file), "--origin", org, "--arm", "--start",
                                   "--until-complete", "--disarm", "--timeout", str(wall_bound),
                                   "--connect-timeout", "180", "--out", str(out / "ground"),
                                   "--quiet", *gkey], out / "ground.log")
        deadline = time.monotonic() + wall_bound + 60
        while time.monotonic() < deadline:
            rc_ground = kids.procs["ground"].poll()
            if rc_ground is not None:
                break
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
    from batch.plots import plot_closed_loop
    plot_closed_loop(got["result"], out, sc.name)
    con.print(f"mission {'completed' if rc_ground == 0 else 'FAILED'} in {wall:.0f} s wall "
              f"({m['sim_time_s']:.0f} s simulated); tracking RMS {m['rms_pos_error_m']:.2f} m, "
              f"estimate horizontal RMS {m.get('est_rms_horiz_error_m', float('nan')):.2f} m; "
              f"wrote {out}/ (metrics.json, closed_loop.png, ground/ground.tlog, ground/*.png)")
    return 0 if rc_ground == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
