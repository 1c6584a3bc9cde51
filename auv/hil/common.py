"""What the plant and autopilot processes share at their edge: the command-line options,
loading and validating the scenario for a process run, and event lines on stderr."""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from auv.bus.inbox import spin_default
from auv.bus.transport import TRANSPORTS, TransportConfig
from auv.scenario import Scenario, load_scenario
from auv.vehicle.config import ConfigError

CLOCKS = ("realtime", "lockstep")


@dataclass
class ProcessArgs:
    scenario: Scenario
    transport: TransportConfig
    clock: str
    out: Path
    ready_timeout: float
    chunk_rows: int
    cmd_timeout: float = 0.5
    truth_every: int = 20
    speedup: float | None = None      # lockstep: at most this many times real time (plant)
    spin_s: float = 0.0               # lockstep: s a wait polls before it sleeps (Inbox.spin_s)


def add_process_args(ap: argparse.ArgumentParser, listen_default: bool) -> None:
    ap.add_argument("scenario", type=Path, help="scenario YAML (configs/scenarios/...)")
    ap.add_argument("--transport", choices=TRANSPORTS, default="zenoh")
    ap.add_argument("--clock", choices=CLOCKS, default="lockstep")
    ap.add_argument("--endpoint", default="tcp/127.0.0.1:7447",
                    help="zenoh endpoint on loopback (the plant listens, the others connect)")
    ap.add_argument("--can-interface", default="remote", help="python-can interface (socketcan on a vehicle)")
    ap.add_argument("--can-channel", default="ws://127.0.0.1:54701/", help="python-can channel")
    ap.add_argument("--vehicle", type=int, default=0, help="vehicle id (0..255)")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default runs/<name>-hil)")
    ap.add_argument("--duration", type=float, default=None, help="override the scenario duration (s)")
    ap.add_argument("--overrides", default="{}", help="JSON object merged into the scenario")
    ap.add_argument("--ready-timeout", type=float, default=60.0, help="s to wait for the peer process")
    ap.add_argument("--chunk-rows", type=int, default=2000, help="rows per log chunk on disk")
    ap.add_argument("--spin-us", type=float, default=None, metavar="US",
                    help="lockstep: µs each wait for the other process polls (yielding the core) "
                         "before it sleeps, 0..5000: a tick 10-16 %% faster at 200 for a third more "
                         "CPU on two idle cores (default: 200 on 4 or more CPUs, else 0)")
    ap.set_defaults(listen=listen_default)


def scenario_overrides(args: argparse.Namespace) -> dict:
    try:
        over = json.loads(args.overrides)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"--overrides: not valid JSON ({exc.msg})") from None
    if not isinstance(over, dict):
        raise ConfigError("--overrides: expected a JSON object")
    if args.duration is not None:
        over["duration"] = args.duration
    return over


def load_for_process(args: argparse.Namespace, role: str,
                     build: Callable[[Scenario], object]) -> ProcessArgs | None:
    """Scenario + options, validated; None after printing a one-line error. ``build``: the
    process's own dry build (what it will run, built once and thrown away), so an error only
    building can show is this one line too, before the process opens its transport."""
    try:
        sc = load_scenario(args.scenario, scenario_overrides(args))
        check_hil_scenario(sc)
        build(sc)
        tc = TransportConfig(kind=args.transport, vehicle=args.vehicle,
                             n_thr=sc.vehicle.thrusters.n, endpoint=args.endpoint,
                             listen=args.listen, can_interface=args.can_interface,
                             can_channel=args.can_channel)
    except (ConfigError, ValueError) as exc:
        print(f"{role}: config error: {exc}", file=sys.stderr)
        return None
    spin_us = getattr(args, "spin_us", None)
    if (msg := spin_error(spin_us)) is not None:
        print(f"{role}: config error: --spin-us {msg}", file=sys.stderr)
        return None
    out = args.out or Path("runs") / f"{sc.name}-hil"
    out.mkdir(parents=True, exist_ok=True)
    if args.clock != "lockstep":
        spin_us = 0.0
    elif spin_us is None:
        spin_us = spin_default(len(os.sched_getaffinity(0)))
    return ProcessArgs(sc, tc, args.clock, out, args.ready_timeout, args.chunk_rows,
                       spin_s=spin_us * 1e-6)


def check_hil_scenario(sc: Scenario) -> None:
    """The process stack runs output feedback on thrusters: the autopilot only sees sensors."""
    if sc.controller is None:
        raise ConfigError(f"{sc.path.name}: a process run needs a controller (open-loop runs are batch only)")
    if sc.sensors is None or sc.observer is None:
        raise ConfigError(f"{sc.path.name}: a process run needs sensors and an observer (the autopilot "
                          "only sees sensors); add them, or use `auv hil --observer fused`")
    if sc.actuator != "thrusters":
        raise ConfigError(f"{sc.path.name}: plant.actuator: a process run needs thrusters "
                          f"(got {sc.actuator!r})")
    if not sc.observer.uses_estimate:
        raise ConfigError(f"{sc.path.name}: observer.feedback: a process run is output feedback "
                          "(estimate); truth feedback is a batch study")


def histogram_ms(h) -> dict:
    """A ``auv.hil.clock.Histogram`` of seconds as {p50, p99, mean, max, n} in ms (for the stats
    files; the mean from the bins, the last bin counted at its lower edge)."""
    import numpy as np
    mean = float(np.dot(h.counts, np.arange(h.counts.size) + 0.5) * h.res / h.n) if h.n else float("nan")
    return {"p50": 1e3 * h.percentile(50), "p99": 1e3 * h.percentile(99), "mean": 1e3 * mean,
            "max": 1e3 * h.max, "n": h.n}


def log_event(role: str, text: str) -> None:
    print(f"[{role} {time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


class GuardedSender:
    """Publish on a transport from a vehicle loop: a send error is counted and reported once,
    never raised into the loop (a dead CAN server or zenoh peer must not stop the vehicle)."""

    def __init__(self, transport, role: str) -> None:
        self.transport = transport
        self.role = role
        self.errors = 0

    def __call__(self, msg) -> None:
        try:
            self.transport.publish(msg)
        except Exception as exc:
            self._error(exc)

    def batch(self, msgs) -> None:
        """Several messages as one transmission where the transport can (``publish_batch``:
        a lockstep tick with the samples it carries), else one by one."""
        send = getattr(self.transport, "publish_batch", None)
        try:
            if send is not None:
                send(msgs)
            else:
                for m in msgs:
                    self.transport.publish(m)
        except Exception as exc:
            self._error(exc)

    def _error(self, exc: Exception) -> None:
        self.errors += 1
        if self.errors == 1:
            log_event(self.role, f"send error (counted): {type(exc).__name__}: {exc}")


def add_spin_arg(ap: argparse.ArgumentParser) -> None:
    """``--spin-us`` of a launcher (``auv hil``, ``auv run``), passed on to both processes."""
    ap.add_argument("--spin-us", type=float, default=None, metavar="US",
                    help="lockstep: µs each process's waits poll before they sleep (0..5000; "
                         "default: 200 on 4 or more CPUs, else 0; see the processes' --help)")


def spin_flags(spin_us: float | None) -> list[str]:
    """The processes' ``--spin-us`` flag for a launcher's value (none when not given)."""
    return [] if spin_us is None else ["--spin-us", f"{spin_us!r}"]


def spin_note(spin_s: float) -> str:
    """The start line's mention of the waits' polling (empty without it)."""
    return f", waits poll {spin_s * 1e6:.0f} us" if spin_s > 0 else ""


def spin_error(spin_us: float | None) -> str | None:
    """Why ``--spin-us`` cannot be used as given (None: it can): 0..5000 µs."""
    if spin_us is None or 0.0 <= spin_us <= 5000.0:
        return None
    return f"must be within 0..5000 µs, got {spin_us:g}"


def speedup_error(speedup: float | None, clock: str) -> str | None:
    """Why ``--speedup`` cannot be used as given (None: it can): a number > 0, lockstep only."""
    if speedup is None:
        return None
    if not (speedup > 0 and math.isfinite(speedup)):
        return f"must be a number > 0, got {speedup:g}"
    if clock != "lockstep":
        return "paces the lockstep clock (a realtime run is at 1x already)"
    return None
