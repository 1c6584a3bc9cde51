"""What the operator sees: a ``rich`` live table, or one progress line every few seconds.

Both read only the ground station's telemetry cache (``GroundStation.latest``, ``named``,
``vehicle_time``, ``failsafes``, ``texts``), never the link, so drawing can never hold up a
wait.
"""
from __future__ import annotations

import math
import sys
import time
from typing import TextIO

from pymavlink.dialects.v20 import common as mav

STALE_S = 3.0
UNHEALTHY_NAMES = {
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO: "INS", mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE: "depth",
    mav.MAV_SYS_STATUS_SENSOR_GPS: "GNSS", mav.MAV_SYS_STATUS_AHRS: "observer",
    mav.MAV_SYS_STATUS_SENSOR_BATTERY: "battery", mav.MAV_SYS_STATUS_PREARM_CHECK: "pre-arm",
}
CHARGE = {mav.MAV_BATTERY_CHARGE_STATE_OK: "ok", mav.MAV_BATTERY_CHARGE_STATE_LOW: "LOW",
          mav.MAV_BATTERY_CHARGE_STATE_CRITICAL: "CRITICAL",
          mav.MAV_BATTERY_CHARGE_STATE_EMERGENCY: "EMERGENCY"}
FIX = {0: "no receiver", 1: "no fix", 2: "2D fix", 3: "3D fix", 4: "DGPS fix", 5: "RTK float",
       6: "RTK fixed"}


def _f(x, fmt: str = ".2f") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def snapshot(gs, progress=None) -> dict[str, str]:
    """Every field shown, as text (the table and the progress line use the same values)."""
    out: dict[str, str] = {}
    out["mode"] = gs.mode or "-"
    tv = gs.vehicle_time()
    out["vehicle time"] = "-" if tv is None else f"{tv:.1f} s (time_boot_ms)"
    out["armed"] = "ARMED" if gs.armed else "disarmed"
    lp = gs.latest("LOCAL_POSITION_NED", STALE_S)
    out["position"] = (f"N {lp.x:.1f}  E {lp.y:.1f} m" if lp else "-")
    out["depth"] = f"{lp.z:.2f} m" if lp else "-"
    at = gs.latest("ATTITUDE", STALE_S)
    out["attitude"] = (f"roll {math.degrees(at.roll):.1f}  pitch {math.degrees(at.pitch):.1f}  "
                       f"yaw {math.degrees(at.yaw) % 360:.1f} deg" if at else "-")
    nav = gs.latest("NAV_CONTROLLER_OUTPUT", STALE_S)
    out["errors"] = (f"to ref {nav.wp_dist} m  depth {nav.alt_error:+.2f} m  "
                     f"xtrack {nav.xtrack_error:.2f} m" if nav else "-")
    sv = gs.latest("SERVO_OUTPUT_RAW", STALE_S)
    if sv:
        pwm = [getattr(sv, f"servo{i}_raw") for i in range(1, 17)]
        out["thrusters"] = " ".join(f"{(p - 1500) / 4:+.0f}%" for p in pwm if p)
    else:
        out["thrusters"] = "-"
    bs = gs.latest("BATTERY_STATUS", STALE_S)
    out["battery"] = (f"{bs.voltages[0] / 1000:.2f} V  {bs.current_battery / 100:.1f} A  "
                      f"{bs.battery_remaining} %  {bs.current_consumed} mAh drawn "
                      f"({CHARGE.get(bs.charge_state, bs.charge_state)})" if bs else "-")
    gp = gs.latest("GPS_RAW_INT", STALE_S)
    out["GNSS"] = ("-" if gp is None else FIX.get(gp.fix_type, str(gp.fix_type))
                   + (f", {gp.h_acc / 1000:.1f} m" if gp.fix_type >= 2 and gp.h_acc else ""))
    hz, late = gs.named.get("loop_hz"), gs.named.get("late_p99")
    out["loop"] = f"{_f(hz, '.1f')} Hz, late p99 {_f(late, '.2f')} ms"
    fs = [f"{k}: {v}" if v else k for k, v in gs.failsafes.items()]
    ss = gs.latest("SYS_STATUS", STALE_S)
    if ss:
        bad = [name for bit, name in UNHEALTHY_NAMES.items()
               if ss.onboard_control_sensors_enabled & bit
               and not ss.onboard_control_sensors_health & bit]
        if bad:
            fs.append("unhealthy: " + ", ".join(bad))
    out["failsafes"] = "; ".join(fs) if fs else "none"
    mc = gs.latest("MISSION_CURRENT")
    if mc:
        st = {0: "unknown", 1: "no mission", 2: "not started", 3: "active", 4: "paused",
              5: "complete"}.get(mc.mission_state, str(mc.mission_state))
        reached = gs.reached[-1] if gs.reached else "none"
        out["mission"] = f"item {mc.seq} of {mc.total} ({st}), last reached {reached}"
    else:
        out["mission"] = "-"
    hb_age = time.monotonic() - gs.received_at.get("HEARTBEAT", -math.inf)
    out["link"] = "no heartbeat" if hb_age > STALE_S else f"ok ({hb_age:.1f} s)"
    last = gs.texts[-1][2] if gs.texts else ""
    out["message"] = last or "-"
    return out


def render(gs, progress=None):
    from rich.table import Table
    t = Table(title=f"AUV ground station  {gs.url}", show_header=False, expand=False)
    t.add_column(style="bold cyan")
    t.add_column()
    for k, v in snapshot(gs, progress).items():
        style = ""
        if k == "armed" and v == "ARMED":
            style = "bold red"
        elif k == "failsafes" and v != "none":
            style = "bold yellow"
        elif k == "battery" and ("LOW" in v or "CRITICAL" in v):
            style = "bold yellow" if "LOW" in v else "bold red"
        t.add_row(k, v, style=style)
    return t


class LiveView:
    """A ``rich.live.Live`` table, redrawn ``refresh_hz`` times per second by ``update``."""

    def __init__(self, gs, refresh_hz: float = 4.0) -> None:
        from rich.live import Live
        self.gs = gs
        self.period = 1.0 / refresh_hz
        self._next = 0.0
        self.live = Live(render(gs), refresh_per_second=refresh_hz, auto_refresh=False)

    def __enter__(self) -> "LiveView":
        self.live.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.live.__exit__(*exc)

    def update(self, progress=None) -> None:
        now = time.monotonic()
        if now >= self._next:
            self._next = now + self.period
            self.live.update(render(self.gs, progress), refresh=True)


class ProgressLines:
    """Non-interactive: one line every ``period`` s, and each new STATUSTEXT as it comes."""

    def __init__(self, gs, period: float = 5.0, stream: TextIO | None = None) -> None:
        self.gs, self.period = gs, period
        self.stream = stream or sys.stdout
        self._next = time.monotonic() + period
        self._n_texts = gs.n_texts
        self._t0 = time.monotonic()

    def __enter__(self) -> "ProgressLines":
        return self

    def __exit__(self, *exc) -> None:
        self.update(force=True)

    def update(self, progress=None, force: bool = False) -> None:
        new = min(self.gs.n_texts - self._n_texts, len(self.gs.texts))
        for _, _, text in list(self.gs.texts)[len(self.gs.texts) - new:]:
            print(f"[vehicle] {text}", file=self.stream, flush=True)
        self._n_texts = self.gs.n_texts
        now = time.monotonic()
        if force or now >= self._next:
            self._next = now + self.period
            s = snapshot(self.gs, progress)
            print(f"[{now - self._t0:6.1f} s] vehicle t {s['vehicle time'].split(' (')[0]} | "
                  f"{s['mode']} {s['armed']} | {s['position']} "
                  f"depth {s['depth']} | {s['mission']} | {s['errors']} | failsafes "
                  f"{s['failsafes']}", file=self.stream, flush=True)
