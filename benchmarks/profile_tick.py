"""Where the time goes, per control tick: a sampling profile (py-spy) of the lockstep process
stack, one table per process, each sample charged to the stage its innermost project frame
belongs to (observer, guidance, law, allocation, lag, log row, sensors, plant, codec, transport,
MAVLink, loop). The in-process breakdown (timed stage by stage, no sampler) is
``benchmarks/bench_tick.py``.

    python benchmarks/profile_tick.py [--duration 200] [--transport zenoh] [--rate 250]

py-spy samples every thread that is running (not idle ones), ``--rate`` times a second; the
figures are sample shares times the process's CPU time per tick, so they are estimates
(a few % at 200 s).
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from collections import Counter, defaultdict
from pathlib import Path

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]
SC = ROOT / "configs" / "scenarios" / "ch5_spiral.yaml"

# (stage, pattern on "function (file:line)"), first match from the innermost frame outwards
STAGES: list[tuple[str, re.Pattern]] = [(name, re.compile(p)) for name, p in [
    ("observer", r"autopilot/observers/"),
    ("guidance", r"autopilot/guidance/"),
    ("law", r"autopilot/control/"),
    ("allocation", r"autopilot/allocation\.py"),
    ("lag / actuation", r"\((ThrusterLag|Actuation)\.|vehicle/thrusters\.py"),
    ("log row", r"auv/hil/log\.py|MemoryLog|\(Autopilot\.step .*core\.py"),
    ("MCAP log", r"auv/record/|auv/hil/mcap_log\.py|foxglove"),
    ("sensors", r"sensors/"),
    ("plant", r"plant_sim/(plant|integrator|current|simulate)\.py|vehicle/(dynamics|kinematics|processes|battery|model)\.py"),
    ("codec", r"auv/bus/(wire|can_codec|can_layout)\.py|cantools/|struct"),
    ("transport", r"auv/bus/(zenoh_transport|can_transport|inbox|transport)\.py|zenoh|can/interfaces|can/bus|socket"),
    ("MAVLink", r"autopilot/process/mavlink/|pymavlink/"),
    ("results (histories, metrics, npz)", r"auv/hil/launcher\.py|auv/batch/|zipfile|numpy/lib/_npyio"),
    ("loop", r"autopilot/process/loop\.py|plant_sim/process\.py|auv/hil/clock\.py|autopilot/core\.py"),
]]


WAITING = "native thread"     # a library's thread parked in native code (zenoh's callback thread)
PARKED = "wait"               # a Python thread waiting (Condition/Event.wait, the inbox's wait)


_PARKED = re.compile(r"^(Condition\.wait|Event\.wait|Inbox\.drain_stamped|_flush_loop) ")


def stage_of(stack: list[str]) -> str:
    if stack and stack[-1].startswith("Thread.run "):
        return WAITING
    if stack and _PARKED.match(stack[-1]):     # a Python thread parked in a wait (the MCAP
        return PARKED                          # flusher's timer, the loop waiting for a message)
    joined = ";".join(stack)
    if "numba/core/compiler" in joined or "numba/core/typed_passes" in joined:
        return "JIT compile (cold cache)"
    if "<frozen importlib" in joined:
        return "imports"
    for frame in reversed(stack):                   # innermost first
        for name, pat in STAGES:
            if pat.search(frame):
                return name
    return "other"


def parse(raw: Path) -> dict[str, Counter]:
    """Samples per process kind ("plant", "autopilot") and stage."""
    out: dict[str, Counter] = defaultdict(Counter)
    for line in raw.read_text().splitlines():
        stack_s, _, n = line.rpartition(" ")
        frames = stack_s.split(";")
        heads = [i for i, f in enumerate(frames) if f.startswith("process ")]
        if not heads:
            continue
        head = frames[heads[-1]]                # a child's stack sits under its parent's frame
        kind = "plant" if "-m plant_sim" in head else \
               "autopilot" if "-m autopilot" in head else "launcher"
        out[kind][stage_of(frames[heads[-1] + 1:])] += int(n)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=200.0, help="simulated s")
    ap.add_argument("--transport", choices=("zenoh", "can"), default="zenoh")
    ap.add_argument("--rate", type=int, default=250, help="py-spy samples per second")
    args = ap.parse_args()
    con = Console(width=120)
    if shutil.which("py-spy") is None:
        sys.exit("py-spy is not installed: python -m pip install -e '.[bench]'")
    tmp = Path(tempfile.mkdtemp(prefix="profile_tick_"))
    over = {"sensors": "../sensors/default.yaml", "observer": {"type": "fused", "feedback": "estimate"},
            "t_metrics_end": None, "reference": {"t_ramp": min(60.0, args.duration / 4)}}
    raw = tmp / "samples.txt"
    cmd = ["py-spy", "record", "--subprocesses", "-r", str(args.rate), "-f", "raw", "-o", str(raw),
           "--", sys.executable, "-m", "auv.cli", "hil", str(SC), "--clock", "lockstep",
           "--transport", args.transport, "--duration", str(args.duration), "--set", json.dumps(over),
           "--out", str(tmp / "run"), "--no-plots"]
    con.print(f"profiling {args.duration:g} s of ch5_spiral + fused, lockstep over {args.transport} ...")
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    ps = json.loads((tmp / "run" / "plant_stats.json").read_text())
    ast = json.loads((tmp / "run" / "autopilot_stats.json").read_text())
    ticks = ast["loop"]["ticks"]
    wall = ps["wall_time_s"]
    con.print(f"{ticks} ticks in {wall:.1f} s wall ({ps['real_time_factor']:.1f}x real time): "
              f"{wall / ticks * 1e6:.0f} us per tick end to end")
    counts = parse(raw)
    for kind in ("autopilot", "plant", "launcher"):
        c = counts.get(kind, Counter())
        waiting = c.pop(WAITING, 0)
        parked = c.pop(PARKED, 0)
        total = sum(c.values())
        if not total:
            continue
        per_tick = total / args.rate / ticks * 1e6          # busy us per tick in this process
        if kind == "launcher":       # it waits during the run: its cost is start-up and collection
            t = Table(title=f"launcher (auv hil): {total / args.rate:.1f} s busy in all")
            scale, unit = 1.0 / args.rate, "s"
        else:
            t = Table(title=f"{kind} process: {per_tick:.0f} us busy per tick ({total} samples; "
                            f"{waiting} more in a {WAITING} and {parked} in a Python-level "
                            f"{PARKED} left out)")
            scale, unit = per_tick / total, "us / tick"
        for col in ("stage", unit, "share"):
            t.add_column(col, justify="right")
        for name, n in c.most_common():
            t.add_row(name, f"{n * scale:.1f}" if unit == "s" else f"{n * scale:.0f}", f"{n / total:.0%}")
        con.print(t)
    con.print(f"(raw samples in {raw})")


if __name__ == "__main__":
    main()
