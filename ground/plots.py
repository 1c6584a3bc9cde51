"""After a run: the tlog read back (pymavlink's ``mavlogfile``), four plots and a summary.

The plots are drawn from the tlog, not from memory, so any tlog of this vehicle can be
plotted again later (``plot_tlog``) and a run's plots show exactly what was recorded.

- ``track.png``: (east, north) from LOCAL_POSITION_NED against the mission's waypoints, which
  are converted to NED about the origin (``vehicle.geo.geodetic_to_ned`` via
  ``ground.missions.items_to_ned``).
- ``depth.png``: LOCAL_POSITION_NED.z against time, with the depth of each waypoint.
- ``errors.png``: NAV_CONTROLLER_OUTPUT wp_dist (horizontal distance to the reference) and
  alt_error against time, and the cross-track error computed here.
- ``thrusters.png``: SERVO_OUTPUT_RAW channels in use (µs) against time.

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

from vehicle.mission import MissionItem, Origin

SERVO_FIELDS = [f"servo{i}_raw" for i in range(1, 17)]


@dataclass
class Series:
    """Time series out of a tlog; t in s since the first message."""

    t0: float = math.nan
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
    """The series of one vehicle (``sysid``; None: the first non-GCS HEARTBEAT's) from a tlog."""
    from ground.station import mavutil        # MAVLink 2 selected
    s = Series()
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
            if sysid is None and kind == "HEARTBEAT" and m.type != 6:      # 6: MAV_TYPE_GCS
                sysid = m.get_srcSystem()
            if m.get_srcSystem() != sysid:
                continue
            s.counts[kind] = s.counts.get(kind, 0) + 1
            t = m._timestamp - s.t0
            if kind == "LOCAL_POSITION_NED":
                s.pos_t.append(t)
                s.pos.append((m.x, m.y, m.z))
            elif kind == "NAV_CONTROLLER_OUTPUT":
                s.nav_t.append(t)
                s.nav.append((m.wp_dist, m.alt_error, m.xtrack_error))
            elif kind == "SERVO_OUTPUT_RAW":
                s.servo_t.append(t)
                s.servo.append([getattr(m, f, 0) for f in SERVO_FIELDS])
            elif kind == "ATTITUDE":
                s.att_t.append(t)
            elif kind == "MISSION_ITEM_REACHED":
                s.reached.append((t, m.seq))
    finally:
        log.close()
    return s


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
    from ground.missions import items_to_ned
    out: dict = {"messages": dict(sorted(s.counts.items())), "items": len(items),
                 "items_reached": sorted({q for _, q in s.reached}),
                 "origin": None if origin is None else [origin.lat, origin.lon, origin.alt]}
    pos = np.asarray(s.pos, dtype=float).reshape(-1, 3)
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


def write_plots(s: Series, items: Sequence[MissionItem], origin: Origin | None,
                out_dir: str | Path) -> list[Path]:
    """The four PNGs (module docstring) into ``out_dir``; returns their paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ground.missions import items_to_ned

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pos = np.asarray(s.pos, dtype=float).reshape(-1, 3)
    pos_t = np.asarray(s.pos_t, dtype=float)
    wp = (items_to_ned(list(items), origin) if items and origin is not None
          else np.zeros((0, 3)))
    wp_ok = wp[np.all(np.isfinite(wp), axis=1)] if len(wp) else wp
    paths = []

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
    ax.legend()
    ax.set_title("track vs mission" + ("" if origin is not None else " (no origin: no mission)"))
    paths.append(_save(fig, out / "track.png", plt))

    fig, ax = plt.subplots(figsize=(8, 4))
    if len(pos):
        ax.plot(pos_t, pos[:, 2], label="depth (LOCAL_POSITION_NED.z)")
    for i in range(len(wp)):
        if np.isfinite(wp[i, 2]):
            ax.axhline(wp[i, 2], color="tab:orange", lw=0.5, ls="--")
    ax.invert_yaxis()
    ax.set_xlabel("t [s]")
    ax.set_ylabel("depth [m]")
    ax.grid(True)
    ax.legend()
    paths.append(_save(fig, out / "depth.png", plt))

    fig, ax = plt.subplots(figsize=(8, 4))
    nav = np.asarray(s.nav, dtype=float).reshape(-1, 3)
    if len(nav):
        ax.plot(s.nav_t, nav[:, 0], label="distance to reference (wp_dist)")
        ax.plot(s.nav_t, nav[:, 1], label="depth error (alt_error)")
    if len(wp_ok) and len(pos):
        ax.plot(pos_t, cross_track(pos_t, pos, wp, s.reached), label="cross-track")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("m")
    ax.grid(True)
    ax.legend()
    paths.append(_save(fig, out / "errors.png", plt))

    fig, ax = plt.subplots(figsize=(8, 4))
    sv = np.asarray(s.servo, dtype=float).reshape(-1, 16)
    for j in range(16):
        if len(sv) and np.any(sv[:, j] != 0):
            ax.plot(s.servo_t, sv[:, j], label=f"thruster {j + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("PWM [µs] (1500 neutral)")
    ax.grid(True)
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    paths.append(_save(fig, out / "thrusters.png", plt))
    return paths


def _save(fig, path: Path, plt) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_tlog(tlog: str | Path, items: Sequence[MissionItem], origin: Origin | None,
              out_dir: str | Path, extra: dict | None = None) -> dict:
    """Read ``tlog``, write the plots and ``summary.json`` into ``out_dir``; the summary."""
    s = read_tlog(tlog)
    write_plots(s, items, origin, out_dir)
    summary = summarize(s, items, origin, extra)
    (Path(out_dir) / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
