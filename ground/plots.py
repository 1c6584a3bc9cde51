"""After a run: the tlog read back (pymavlink's ``mavlogfile``), four plots and a summary.

The plots are drawn from the tlog, not from memory, so any tlog of this vehicle can be
plotted again later (``plot_tlog``) and a run's plots show exactly what was recorded.

Every plot is titled with the mission's name. Time is **mission time**: the vehicle's own
clock (``time_boot_ms`` of its messages; simulation time in a lockstep run), in s from the
mission start. A message without a time field (NAV_CONTROLLER_OUTPUT, SERVO_OUTPUT_RAW,
HEARTBEAT, COMMAND_ACK, MISSION_ITEM_REACHED, ...) is placed between the vehicle's timed
messages before and after it, by the tlog's stamps (the vehicle sends a tick's messages
together, so it gets the time of the tick it came with). The mission start is the vehicle time at
which it accepted MAV_CMD_MISSION_START, or of its first HEARTBEAT armed in AUTO if that came
first; a log without either is measured from the vehicle's first timed message (the axis says
so). The tlog's own timestamps (wall time at the ground station) are not used for the axis.

- ``track.png``: (east, north) from LOCAL_POSITION_NED against the mission's waypoints, which
  are converted to NED about the origin (``auv.vehicle.geo.geodetic_to_ned`` via
  ``auv.scenario.missions.items_to_ned``).
- ``depth.png``: LOCAL_POSITION_NED.z (depth, positive down) against mission time, with the
  depth of each waypoint and the surface (z = 0, always on the axis).
- ``errors.png``: NAV_CONTROLLER_OUTPUT wp_dist (horizontal distance to the reference) and
  alt_error against mission time, and the cross-track error computed here.
- ``thrusters.png``: SERVO_OUTPUT_RAW channels in use (µs) against mission time.
The time plots mark the moment the vehicle was disarmed (``--linger`` records after it).

Cross-track error (the summary's): the horizontal distance from each LOCAL_POSITION_NED sample
to the mission path, the polyline (start position, waypoint 0, waypoint 1, ...) through the
items that have a position; each sample is measured against the leg it is on (from the last
item reached to the next), so a sample is never credited to a leg it has not started.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from auv.vehicle.mission import MissionItem, Origin
from ground.mavlink2 import VehicleClock, mavutil   # MAVLink 2 selected; VehicleClock re-exported

# a fixed legend corner: matplotlib's "best" tests every plotted point against each candidate
# place, about 2 s of the plots of a 1000 s run
LEGEND_LOC = "upper right"
SERVO_FIELDS = [f"servo{i}_raw" for i in range(1, 17)]


MAV_CMD_MISSION_START = 300
MAV_CMD_COMPONENT_ARM_DISARM = 400
MODE_AUTO = 3                                          # ArduSub's custom_mode
ARMED_FLAG = 128                                       # MAV_MODE_FLAG_SAFETY_ARMED
GCS_TYPE = 6                                           # MAV_TYPE_GCS


@dataclass
class Series:
    """Time series out of a tlog; every t is mission time (module docstring), s."""

    t0: float = math.nan                               # tlog (wall) time of the first message
    mission_start: float = math.nan                    # vehicle time of the mission start, s
    time_origin: str = "mission start"                 # or "first vehicle message"
    vehicle_span: tuple = (math.nan, math.nan)         # first and last vehicle time seen, s
    armed: list = field(default_factory=list)          # (t, armed) at each change
    disarmed_at: float = math.nan                      # first disarm after the start, t
    pos_t: list = field(default_factory=list)
    pos: list = field(default_factory=list)            # (n, 3) NED
    nav_t: list = field(default_factory=list)
    nav: list = field(default_factory=list)            # (wp_dist, alt_error, xtrack_error)
    servo_t: list = field(default_factory=list)
    servo: list = field(default_factory=list)          # (16,) µs
    att_t: list = field(default_factory=list)
    reached: list = field(default_factory=list)        # (t, seq)
    counts: dict = field(default_factory=dict)


def read_tlog(path: str | Path, sysid: int | None = None) -> Series:
    """The series of one vehicle (``sysid``; None: the first non-GCS HEARTBEAT's) from a tlog,
    on mission time (module docstring)."""
    s = Series()
    clock = VehicleClock()
    timed_w: list[float] = []                 # tlog stamp and vehicle time of each timed message
    timed_v: list[float] = []
    raw: dict[str, list] = {k: [] for k in ("pos_t", "nav_t", "servo_t", "att_t", "reached_t",
                                            "starts", "arm")}
    arm_asked: bool | None = None             # param1 of the GCS's last ARM_DISARM
    armed: bool | None = None
    log = mavutil.mavlink_connection(str(path), dialect="common")
    try:
        while True:
            m = log.recv_msg()
            if m is None:
                break
            kind = m.get_type()
            if kind == "BAD_DATA":
                continue
            if math.isnan(s.t0):
                s.t0 = m._timestamp
            if sysid is None and kind == "HEARTBEAT" and m.type != GCS_TYPE:
                sysid = m.get_srcSystem()
            if m.get_srcSystem() != sysid:
                if kind == "COMMAND_LONG" and m.command == MAV_CMD_COMPONENT_ARM_DISARM:
                    arm_asked = m.param1 > 0.5          # what an ACCEPTED ack will mean
                continue
            s.counts[kind] = s.counts.get(kind, 0) + 1
            if getattr(m, "time_boot_ms", None) is not None:
                timed_w.append(m._timestamp)
                timed_v.append(clock.update(m))
                t = (None, timed_v[-1])
            else:                                       # resolved below, between its neighbours
                t = (len(timed_v) - 1, m._timestamp)
            now_armed = armed
            if kind == "HEARTBEAT" and m.type != GCS_TYPE:
                now_armed = bool(m.base_mode & ARMED_FLAG)
                if now_armed and m.custom_mode == MODE_AUTO:
                    raw["starts"].append(t)
            elif kind == "COMMAND_ACK" and m.result == 0:           # MAV_RESULT_ACCEPTED
                if m.command == MAV_CMD_MISSION_START:
                    raw["starts"].append(t)
                elif m.command == MAV_CMD_COMPONENT_ARM_DISARM and arm_asked is not None:
                    now_armed = arm_asked
            if now_armed is not None and now_armed != armed:
                raw["arm"].append((t, now_armed))
                armed = now_armed
            if kind == "LOCAL_POSITION_NED":
                raw["pos_t"].append(t)
                s.pos.append((m.x, m.y, m.z))
            elif kind == "NAV_CONTROLLER_OUTPUT":
                raw["nav_t"].append(t)
                s.nav.append((m.wp_dist, m.alt_error, m.xtrack_error))
            elif kind == "SERVO_OUTPUT_RAW":
                raw["servo_t"].append(t)
                s.servo.append([getattr(m, f, 0) for f in SERVO_FIELDS])
            elif kind == "ATTITUDE":
                raw["att_t"].append(t)
            elif kind == "MISSION_ITEM_REACHED":
                raw["reached_t"].append((t, m.seq))
    finally:
        log.close()

    def when(ref: tuple) -> float:
        """Vehicle time of a message: its own, or interpolated on the tlog's stamps between the
        timed messages before and after it (the vehicle sends a tick's messages together)."""
        j, x = ref
        if j is None:
            return x
        if not timed_v:
            return 0.0                                  # no timed message at all
        if j < 0:
            return timed_v[0]
        if j + 1 >= len(timed_v):
            return timed_v[j]
        w0, w1 = timed_w[j], timed_w[j + 1]
        f = min(max((x - w0) / (w1 - w0), 0.0), 1.0) if w1 > w0 else 0.0
        return timed_v[j] + f * (timed_v[j + 1] - timed_v[j])

    first = timed_v[0] if timed_v else 0.0
    starts = [when(r) for r in raw["starts"]]
    s.mission_start = min(starts) if starts else first
    s.time_origin = "mission start" if starts else "first vehicle message"
    t_s = s.mission_start
    s.pos_t = [when(r) - t_s for r in raw["pos_t"]]
    s.nav_t = [when(r) - t_s for r in raw["nav_t"]]
    s.servo_t = [when(r) - t_s for r in raw["servo_t"]]
    s.att_t = [when(r) - t_s for r in raw["att_t"]]
    s.reached = [(when(r) - t_s, q) for r, q in raw["reached_t"]]
    s.vehicle_span = (first, timed_v[-1] if timed_v else first)
    s.armed = [(when(r) - t_s, a) for r, a in raw["arm"]]
    was_armed = False
    for t, a in s.armed:
        if a:
            was_armed = True
        elif was_armed and t >= -1e-9:
            s.disarmed_at = t
            break
    return s


def time_label(s: Series) -> str:
    """The time axis' label: what the time is, measured from what."""
    if s.time_origin == "mission start":
        return "mission time [s] (vehicle time_boot_ms, from the mission start)"
    return "vehicle time [s] (time_boot_ms, from its first message: no mission start seen)"


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    L2 = float(ab @ ab)
    u = 0.0 if L2 == 0.0 else min(max(float((p - a) @ ab) / L2, 0.0), 1.0)
    return float(np.linalg.norm(p - (a + u * ab)))


def cross_track(pos_t: Sequence[float], pos: np.ndarray, wp_ned: np.ndarray,
                reached: Sequence[tuple[float, int]]) -> np.ndarray:
    """Horizontal distance (m) of each sample to the leg it is on (module docstring).
    ``wp_ned`` has a row per mission item (NaN: no position); ``reached`` (t, seq) in order."""
    if len(pos) == 0:
        return np.zeros(0)
    has = [i for i in range(len(wp_ned)) if np.all(np.isfinite(wp_ned[i, :2]))]
    if not has:
        return np.full(len(pos), np.nan)
    start = pos[0, :2]
    out = np.empty(len(pos))
    r = 0
    last_reached = -1
    for k, (t, p) in enumerate(zip(pos_t, pos)):
        while r < len(reached) and reached[r][0] <= t:
            last_reached = max(last_reached, reached[r][1])
            r += 1
        prev = [i for i in has if i <= last_reached]
        nxt = [i for i in has if i > last_reached]
        a = wp_ned[prev[-1], :2] if prev else start
        b = wp_ned[nxt[0], :2] if nxt else a
        out[k] = _seg_dist(p[:2], a, b)
    return out


def summarize(s: Series, items: Sequence[MissionItem], origin: Origin | None,
              extra: dict | None = None) -> dict:
    from auv.scenario.missions import items_to_ned
    out: dict = {"messages": dict(sorted(s.counts.items())), "items": len(items),
                 "items_reached": sorted({q for _, q in s.reached}),
                 "origin": None if origin is None else [origin.lat, origin.lon, origin.alt]}
    out["time_axis"] = time_label(s)
    out["mission_start_vehicle_s"] = _r(s.mission_start)
    out["vehicle_time_span_s"] = [_r(s.vehicle_span[0] - s.mission_start),
                                  _r(s.vehicle_span[1] - s.mission_start)]
    out["disarmed_at_s"] = _r(s.disarmed_at)
    pos = np.asarray(s.pos, dtype=float).reshape(-1, 3)
    out["final_depth_m"] = _r(pos[-1, 2]) if len(pos) else None
    after = pos[np.asarray(s.pos_t) >= s.disarmed_at, 2] if len(pos) and math.isfinite(
        s.disarmed_at) else np.zeros(0)
    out["max_depth_after_disarm_m"] = _r(after.max()) if len(after) else None
    out["min_depth_after_disarm_m"] = _r(after.min()) if len(after) else None
    if len(pos):
        out["final_position_ned"] = [round(float(v), 3) for v in pos[-1]]
        out["max_depth"] = round(float(pos[:, 2].max()), 3)
    xt = None
    if items and origin is not None and len(pos):
        wp = items_to_ned(list(items), origin)
        xt = cross_track(s.pos_t, pos, wp, s.reached)
        fin = xt[np.isfinite(xt)]
        if len(fin):
            out["cross_track_max"] = round(float(fin.max()), 3)
            out["cross_track_rms"] = round(float(np.sqrt(np.mean(fin ** 2))), 3)
    nav = np.asarray(s.nav, dtype=float).reshape(-1, 3)
    if len(nav) and np.any(nav[:, 2] != 0):
        out["nav_xtrack_max"] = round(float(np.abs(nav[:, 2]).max()), 3)
        out["nav_xtrack_rms"] = round(float(np.sqrt(np.mean(nav[:, 2] ** 2))), 3)
    if extra:
        out.update(extra)
    return out


def _r(x: float) -> float | None:
    """Rounded for summary.json; None for NaN (JSON has no NaN)."""
    return round(float(x), 3) if math.isfinite(x) else None


def _mark_disarm(ax, s: Series) -> None:
    if math.isfinite(s.disarmed_at):
        ax.axvline(s.disarmed_at, color="tab:red", lw=1.0, ls=":", label="disarmed")


def figures(s: Series, items: Sequence[MissionItem], origin: Origin | None,
            name: str) -> dict[str, object]:
    """The four figures (module docstring), titled with the mission's ``name``, by file name."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from auv.scenario.missions import items_to_ned

    pos = np.asarray(s.pos, dtype=float).reshape(-1, 3)
    pos_t = np.asarray(s.pos_t, dtype=float)
    wp = (items_to_ned(list(items), origin) if items and origin is not None
          else np.zeros((0, 3)))
    wp_ok = wp[np.all(np.isfinite(wp), axis=1)] if len(wp) else wp
    xlabel = time_label(s)
    figs: dict[str, object] = {}

    fig, ax = plt.subplots(figsize=(7, 6))
    if len(wp_ok):
        ax.plot(wp_ok[:, 1], wp_ok[:, 0], "o--", color="tab:orange", label="mission")
        for i in range(len(wp)):
            if np.all(np.isfinite(wp[i])):
                ax.annotate(str(i), (wp[i, 1], wp[i, 0]), textcoords="offset points",
                            xytext=(4, 4))
    if len(pos):
        ax.plot(pos[:, 1], pos[:, 0], "-", color="tab:blue", label="track")
        ax.plot(pos[0, 1], pos[0, 0], "s", color="tab:blue")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True)
    ax.legend(loc=LEGEND_LOC)
    ax.set_title(f"{name}: track vs mission"
                 + ("" if origin is not None else " (no origin: no mission)"))
    figs["track.png"] = fig

    fig, ax = plt.subplots(figsize=(8, 4))
    depths = [0.0]
    if len(pos):
        ax.plot(pos_t, pos[:, 2], label="depth (LOCAL_POSITION_NED.z)")
        depths += [float(np.nanmin(pos[:, 2])), float(np.nanmax(pos[:, 2]))]
    wp_z = [float(z) for z in wp[:, 2] if np.isfinite(z)] if len(wp) else []
    for k, z in enumerate(wp_z):
        ax.axhline(z, color="tab:orange", lw=0.5, ls="--",
                   label="waypoint depths" if k == 0 else None)
    depths += wp_z
    ax.axhline(0.0, color="tab:cyan", lw=1.5, label="surface")
    ax.annotate("surface", (0.0, 0.0), xycoords=("axes fraction", "data"), xytext=(4, -3),
                textcoords="offset points", va="bottom", color="tab:cyan")
    _mark_disarm(ax, s)
    lo, hi = min(depths), max(depths)
    pad = max(0.05 * (hi - lo), 0.5)
    ax.set_ylim(hi + pad, lo - pad)                     # depth positive down, the surface shown
    ax.set_xlabel(xlabel)
    ax.set_ylabel("depth [m] (positive down)")
    ax.set_title(f"{name}: depth")
    ax.grid(True)
    ax.legend(loc=LEGEND_LOC)
    figs["depth.png"] = fig

    fig, ax = plt.subplots(figsize=(8, 4))
    nav = np.asarray(s.nav, dtype=float).reshape(-1, 3)
    if len(nav):
        ax.plot(s.nav_t, nav[:, 0], label="distance to reference (wp_dist)")
        ax.plot(s.nav_t, nav[:, 1], label="depth error (alt_error)")
    if len(wp_ok) and len(pos):
        ax.plot(pos_t, cross_track(pos_t, pos, wp, s.reached), label="cross-track")
    _mark_disarm(ax, s)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("m")
    ax.set_title(f"{name}: errors")
    ax.grid(True)
    ax.legend(loc=LEGEND_LOC)
    figs["errors.png"] = fig

    fig, ax = plt.subplots(figsize=(8, 4))
    sv = np.asarray(s.servo, dtype=float).reshape(-1, 16)
    for j in range(16):
        if len(sv) and np.any(sv[:, j] != 0):
            ax.plot(s.servo_t, sv[:, j], label=f"thruster {j + 1}")
    _mark_disarm(ax, s)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("PWM [µs] (1500 neutral)")
    ax.set_title(f"{name}: thrusters")
    ax.grid(True)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc=LEGEND_LOC)
    figs["thrusters.png"] = fig
    return figs


def write_plots(s: Series, items: Sequence[MissionItem], origin: Origin | None,
                out_dir: str | Path, name: str = "mission") -> list[Path]:
    """The four PNGs (module docstring) into ``out_dir``; returns their paths."""
    import matplotlib.pyplot as plt
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [_save(fig, out / fname, plt) for fname, fig in figures(s, items, origin, name).items()]


def _save(fig, path: Path, plt) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_tlog(tlog: str | Path, items: Sequence[MissionItem], origin: Origin | None,
              out_dir: str | Path, extra: dict | None = None, name: str = "mission") -> dict:
    """Read ``tlog``, write the plots (titled ``name``) and ``summary.json`` into
    ``out_dir``; the summary."""
    s = read_tlog(tlog)
    write_plots(s, items, origin, out_dir, name)
    summary = summarize(s, items, origin, extra)
    (Path(out_dir) / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
