"""The vehicle side of MAVLink 2 (common dialect), called from the autopilot's control loop.

``MavlinkVehicle.poll(now, state)`` is the only entry point of the loop. It never blocks and
never sleeps: it reads at most ``max_rx_per_poll`` waiting datagrams from each link's
non-blocking UDP socket, handles them, runs the mission-protocol timers and the failsafes, and
sends the telemetry that is due (each stream on its own interval, HEARTBEAT at 1 Hz). Sends are
non-blocking too; a send error is counted, never raised.

- Links (``links.py``): ``url`` and then ``links`` (and ``peers``, as udpout links), each
  ``udpin:HOST:PORT`` (a station sends to it) or ``udpout:HOST:PORT`` (the vehicle sends to a
  station listening there). Every link gets the telemetry and the heartbeats; a reply (COMMAND_ACK,
  mission transfer, PARAM_VALUE of a read, ...) goes back on the link and to the address the
  request came from; state changes (MISSION_CURRENT, STATUSTEXT, an accepted PARAM_SET, ...)
  go to every link. Each link packs with its own sequence counter and signs with its own link
  id (its index), so a station never sees a gap made by traffic on another link.

- Identity: MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_GENERIC, ArduSub's custom_mode numbers
  (``interface.MODES``). system_status: BOOT before the first state, STANDBY disarmed, ACTIVE
  armed, CRITICAL while a failsafe is active. AUTOPILOT_VERSION: version 1.0.0 official
  (0x010000FF) and the capability bits of what is implemented (``CAPABILITIES``).
- Standard modes (mavlink.io/en/services/standard_modes.html), so a ground station that does
  not know ArduSub names the modes and can switch them: AVAILABLE_MODES for each mode
  (REQUEST_MESSAGE 435, param2 = index from 1, 0 = all), CURRENT_MODE on every change and at
  1 Hz, AVAILABLE_MODES_MONITOR at 0.2 Hz, DO_SET_STANDARD_MODE (``STANDARD_MODES``); the
  custom-mode numbers work as before. CURRENT_MODE and the monitor go only on the links where
  a station has used the protocol (asked for AVAILABLE_MODES, CURRENT_MODE or the monitor, or
  set a standard mode): a station on the plain common dialect cannot decode them and would
  count each one as a lost packet.
- PROTOCOL_VERSION (REQUEST_MESSAGE 300 or MAV_CMD_REQUEST_PROTOCOL_VERSION): MAVLink 2, with
  the hash of the definitions the dialect was generated from (``dialect.py``). MAVLink 1 frames
  are parsed without a key and refused (counted ``mavlink1_refused``) with one: they cannot
  be signed.
- HOME_POSITION at 0.2 Hz and on every change (MAV_CMD_DO_SET_HOME; the launch point at first).
- GPS_RAW_INT (when a GNSS receiver is fitted): a 3D fix while fixes arrive (at the surface),
  no fix otherwise. BATTERY_STATUS and the SYS_STATUS battery fields (when a battery monitor
  reports), and the battery failsafe: low and critical levels of remaining charge (mAh) or
  voltage (``FS_BATT_*``), each with an action (continue, POSHOLD, SURFACE).
- SYS_STATUS sensor bits tell what is fitted and healthy: INS (gyro, accelerometer, compass),
  depth (absolute pressure), GPS only with a GNSS receiver, the observer (AHRS), the motor
  outputs, the battery, the pre-arm checks. The acoustic beacon has no bit of its own.
- Commands (COMMAND_LONG and COMMAND_INT) are always answered with COMMAND_ACK addressed to the
  sender; unknown ones with MAV_RESULT_UNSUPPORTED. MAV_CMD_NAV_RETURN_TO_LAUNCH switches to
  SURFACE: an AUV's way home from depth is up (a transit back to the origin is not done here).
- DO_SET_MODE: with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 is ArduSub's custom mode, except
  that PX4's AUTO main mode 4 with sub-mode param3 = 4 (MISSION, what MAVSDK's start_mission
  sends) means AUTO, 3 (LOITER) POSHOLD and 5 (RTL) SURFACE; param2 = 4 with sub-mode 0/NaN is
  GUIDED. Without that flag the base-mode flags choose (AUTO, GUIDED, STABILIZE, MANUAL). The
  SAFETY_ARMED bit of base_mode never arms (ArduPilot does the same).
- Datagrams are parsed one at a time with a reset parser, so a truncated or random datagram
  cannot swallow the next one; everything malformed is counted in ``counters``.
- Signing (MAVLink 2, ``signing.py``): with a key, every message is signed, and only the
  read-only messages in ``UNSIGNED_OK`` are accepted unsigned, on every link; commands, mode
  changes, mission and parameter writes and guided targets must carry a good signature, others
  are dropped and counted (``signing_rejected`` unsigned, ``bad_signature`` wrong key,
  ``replayed`` timestamp not after its stream's last, ``stale_stream`` a new stream more than
  a minute behind). The signature is verified before any stream state is recorded, so a forged
  packet cannot lock a station out. Telemetry is readable without the key.

On a udpin link, telemetry and events go to every client heard in the last
``client_timeout`` s.
"""
from __future__ import annotations

import collections
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pymap3d

from auv.mavlink_shared import load_signing_key, write_signing_key  # noqa: F401 (re-exported)
from auv.vehicle.messages import PowerSample
from auv.vehicle.mission import MissionItem, Origin

from . import mission_protocol as mp
from .dialect import library_hash, spec_hash
from .dialect import load as load_dialect
from .interface import (FS_ACTION_MODE, FS_ACTION_NAMES, FS_CONTINUE, FS_SURFACE,
                        MODE_NAMES, MODES, GuidedTarget, ParamSpec, ParamTable, VehicleCommands,
                        VehicleState)
from .links import Link, parse_link_url
from .signing import SigningGuard, signing_timestamp

mav = load_dialect()      # common + standard modes + PROTOCOL_VERSION (dialect.py)


RHO_SEAWATER = 1025.0        # kg/m^3
G0 = 9.80665                 # m/s^2
P_ATM = 101325.0             # Pa at the surface
FORCE_ARM_MAGIC = 21196      # param2 of ARM_DISARM that skips the pre-arm checks (MAVLink)

# what is implemented: MISSION_ITEM_INT and MISSION_ITEM uploads, MAVLink 2 (and signing),
# float parameters, COMMAND_INT, SET_POSITION_TARGET_LOCAL_NED in GUIDED
CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
VERSION_1_0_0 = 0x010000FF    # major, minor, patch, FIRMWARE_VERSION_TYPE_OFFICIAL (255)

# each mode's standard mode (MAV_STANDARD_MODE), where one applies
STANDARD_MODES: dict[str, int] = {
    "STABILIZE": mav.MAV_STANDARD_MODE_NON_STANDARD,
    "ALT_HOLD": mav.MAV_STANDARD_MODE_ALTITUDE_HOLD,
    "AUTO": mav.MAV_STANDARD_MODE_MISSION,
    "GUIDED": mav.MAV_STANDARD_MODE_NON_STANDARD,
    "SURFACE": mav.MAV_STANDARD_MODE_SAFE_RECOVERY,     # an AUV's way to safety: up
    "POSHOLD": mav.MAV_STANDARD_MODE_POSITION_HOLD,
    "MANUAL": mav.MAV_STANDARD_MODE_NON_STANDARD,
}
MODE_ORDER = tuple(sorted(MODES, key=MODES.get))    # AVAILABLE_MODES index i+1 is MODE_ORDER[i]

# telemetry streams: name -> (message id, default rate in Hz; 0 = only on request)
STREAMS: dict[str, tuple[int, float]] = {
    "HEARTBEAT": (mav.MAVLINK_MSG_ID_HEARTBEAT, 1.0),
    "SYS_STATUS": (mav.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
    "SYSTEM_TIME": (mav.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0),
    "ATTITUDE": (mav.MAVLINK_MSG_ID_ATTITUDE, 10.0),
    "LOCAL_POSITION_NED": (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 5.0),
    "GLOBAL_POSITION_INT": (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5.0),
    "VFR_HUD": (mav.MAVLINK_MSG_ID_VFR_HUD, 4.0),
    "SCALED_PRESSURE": (mav.MAVLINK_MSG_ID_SCALED_PRESSURE, 2.0),
    "SERVO_OUTPUT_RAW": (mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 2.0),
    "NAV_CONTROLLER_OUTPUT": (mav.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, 2.0),
    "POSITION_TARGET_LOCAL_NED": (mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 2.0),
    "MISSION_CURRENT": (mav.MAVLINK_MSG_ID_MISSION_CURRENT, 1.0),
    "NAMED_VALUE_FLOAT": (mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 1.0),
    "HOME_POSITION": (mav.MAVLINK_MSG_ID_HOME_POSITION, 0.2),
    "CURRENT_MODE": (mav.MAVLINK_MSG_ID_CURRENT_MODE, 1.0),
    "AVAILABLE_MODES_MONITOR": (mav.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR, 0.2),
    "GPS_RAW_INT": (mav.MAVLINK_MSG_ID_GPS_RAW_INT, 1.0),            # with a GNSS receiver
    "BATTERY_STATUS": (mav.MAVLINK_MSG_ID_BATTERY_STATUS, 1.0),      # with a battery monitor
}
STREAM_BY_ID = {mid: name for name, (mid, _) in STREAMS.items()}
# streams of the standard-modes protocol: only to the links that use it (see the docstring)
STANDARD_STREAMS = frozenset({"CURRENT_MODE", "AVAILABLE_MODES_MONITOR"})
STANDARD_IDS = frozenset({mav.MAVLINK_MSG_ID_AVAILABLE_MODES, mav.MAVLINK_MSG_ID_CURRENT_MODE,
                          mav.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR})

# accepted without a signature when a key is set: heartbeats and read-only requests
UNSIGNED_OK = frozenset({
    mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_TIMESYNC,
    mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    mav.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, mav.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    mav.MAVLINK_MSG_ID_MISSION_REQUEST, mav.MAVLINK_MSG_ID_RADIO_STATUS,
})

INS_BITS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mav.MAV_SYS_STATUS_SENSOR_3D_MAG)
DEPTH_BIT = mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
GPS_BIT = mav.MAV_SYS_STATUS_SENSOR_GPS                 # only with a GNSS receiver fitted
OBSERVER_BIT = mav.MAV_SYS_STATUS_AHRS
MOTOR_BIT = mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
BATTERY_BIT = mav.MAV_SYS_STATUS_SENSOR_BATTERY         # only with a battery monitor
PREARM_BIT = mav.MAV_SYS_STATUS_PREARM_CHECK
BASE_BITS = INS_BITS | DEPTH_BIT | OBSERVER_BIT | MOTOR_BIT | PREARM_BIT

FAILSAFE_TEXT = {"gcs": "GCS link lost", "sensor": "sensor loss", "beacon": "beacon outage",
                 "battery_low": "battery low", "battery_critical": "battery critical"}
FAILSAFE_ACT = {"gcs": "FS_GCS_ACT", "sensor": "FS_SENS_ACT", "beacon": "FS_BCN_ACT",
                "battery_low": "FS_BATT_LOW_ACT", "battery_critical": "FS_BATT_CRT_ACT"}
BATTERY_LATCHED = ("battery_low", "battery_critical")   # a battery does not recover in a run
UINT16_MAX = 0xFFFF
GNSS_SKY_DEPTH = 0.5  # m: shallower than this (depth sensor) the receiver is expected to fix
UERE_M = 1.5        # m, assumed 1-sigma range error of a standalone receiver: HDOP = sigma / UERE


def failsafe_params(capacity_ah: float | None = None) -> list[ParamSpec]:
    """The vehicle side's own parameters (added to the table it is given). With a battery
    (``capacity_ah``) the battery failsafe's levels (ArduSub's BATT_LOW_* / BATT_CRT_* /
    BATT_FS_*_ACT, here FS_BATT_*): remaining mAh at or below a level, or the voltage below
    its level for ``FS_BATT_TIMER`` s (0: that test off)."""
    bat: list[ParamSpec] = []
    if capacity_ah is not None:
        cap = float(capacity_ah) * 1000.0
        bat = [
            ParamSpec("BATT_CAPACITY", round(cap), 0.0, 1e6, "mAh, the battery's capacity (vehicle config)"),
            ParamSpec("FS_BATT_LOW_MAH", round(0.3 * cap), 0.0, 1e6, "mAh remaining: battery low"),
            ParamSpec("FS_BATT_CRT_MAH", round(0.15 * cap), 0.0, 1e6, "mAh remaining: battery critical"),
            ParamSpec("FS_BATT_LOW_VOLT", 0.0, 0.0, 100.0, "V: battery low (0: off)"),
            ParamSpec("FS_BATT_CRT_VOLT", 0.0, 0.0, 100.0, "V: battery critical (0: off)"),
            ParamSpec("FS_BATT_TIMER", 10.0, 0.0, 120.0, "s below a voltage level before it counts"),
            ParamSpec("FS_BATT_LOW_ACT", FS_CONTINUE, 0, 2, "battery low: 0 warn and continue, 1 POSHOLD, 2 SURFACE"),
            ParamSpec("FS_BATT_CRT_ACT", FS_SURFACE, 0, 2, "battery critical (default SURFACE)"),
        ]
    return bat + [
        ParamSpec("FS_GCS_TIMEOUT", 5.0, 0.5, 120.0, "s without a GCS HEARTBEAT (armed)"),
        ParamSpec("FS_GCS_ACT", FS_CONTINUE, 0, 2,
                  "0 continue (default: an AUV flies its mission without a link), 1 POSHOLD, 2 SURFACE"),
        ParamSpec("FS_SENS_ACT", FS_SURFACE, 0, 2, "INS or depth sensor lost"),
        ParamSpec("FS_BCN_TIMEOUT", 30.0, 1.0, 3600.0, "s without a beacon fix (armed)"),
        ParamSpec("FS_BCN_ACT", FS_CONTINUE, 0, 2, "beacon outage (default: continue on dead reckoning, reported)"),
    ]


def rotation_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """R(Θ) of Fossen: body -> NED for ZYX Euler angles."""
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))
    return np.array([[cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
                     [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
                     [-st, ct * sf, ct * cf]])


def pwm_from_thrust(f: float, f_min: float, f_max: float) -> int:
    """1500 µs neutral, 1900 at f_max, 1100 at f_min (each side scaled on its own limit)."""
    if not math.isfinite(f):
        return 1500
    if f >= 0.0:
        x = f / f_max if f_max > 0 else 0.0
    else:
        x = -f / f_min if f_min < 0 else 0.0
    return int(round(1500 + 400 * min(max(x, -1.0), 1.0)))


def pressure_hpa(depth: float) -> float:
    """Absolute pressure at a depth in sea water (ρ = 1025 kg/m³), hPa."""
    return (P_ATM + RHO_SEAWATER * G0 * depth) / 100.0


def _clip_int(x: float, lo: int, hi: int) -> int:
    if not math.isfinite(x):
        return 0
    return int(min(max(round(x), lo), hi))


@dataclass
class MavlinkConfig:
    origin: Origin
    url: str = "udpin:127.0.0.1:14555"     # the first link (udpin port 0: any free port)
    sysid: int = 1
    compid: int = mav.MAV_COMP_ID_AUTOPILOT1
    allow_remote: bool = False             # links on non-loopback addresses
    links: tuple[str, ...] = ()            # more links: udpin:HOST:PORT, udpout:HOST:PORT
    peers: tuple[tuple[str, int], ...] = ()   # (host, port): each a udpout link (as links)
    signing_key: bytes | None = None       # 32 bytes (load_signing_key)
    gnss: bool = False                     # a GNSS receiver is fitted (GPS_RAW_INT, GPS bit)
    battery_capacity_ah: float | None = None   # a battery monitor is fitted (vehicle config)
    max_rx_per_poll: int = 50
    max_params_per_poll: int = 10
    max_texts_per_poll: int = 5
    client_timeout: float = 60.0
    stream_rates: dict[str, float] = field(default_factory=dict)   # Hz overrides
    prearm_sensors: tuple[str, ...] = ("ins", "depth", "beacon")
    limits: mp.MissionLimits = field(default_factory=mp.MissionLimits)
    mission_retry_s: float = 0.5
    mission_max_tries: int = 5
    flight_sw_version: int = VERSION_1_0_0


@dataclass(frozen=True)
class Via:
    """Where a request came from: the link (its index) and the sender's address."""

    link: int
    addr: tuple[str, int]


class _Stream:
    __slots__ = ("name", "msg_id", "default", "interval", "due")

    def __init__(self, name: str, msg_id: int, rate: float) -> None:
        self.name, self.msg_id = name, msg_id
        self.default = 1.0 / rate if rate > 0 else None
        self.interval = self.default            # s, None: off
        self.due = 0.0


class MavlinkVehicle:
    """See the module docstring. ``commands`` and ``params`` are what the autopilot reads."""

    def __init__(self, config: MavlinkConfig, params: ParamTable | None = None,
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.cfg = config
        self.wall_clock = wall_clock
        self.params = params if params is not None else ParamTable()
        for spec in failsafe_params(config.battery_capacity_ah):
            if spec.name not in self.params:
                self.params.add(spec)
        self.commands = VehicleCommands()
        self.state: VehicleState | None = None
        self.counters: collections.Counter[str] = collections.Counter()
        self.guard: SigningGuard | None = None
        if config.signing_key is not None:
            self.guard = SigningGuard(config.signing_key, UNSIGNED_OK, self.counters,
                                      signing_timestamp(wall_clock()))
        self.links: list[Link] = self._open(config, self.guard, self.counters)
        self.port: int = self.links[0].port          # the first link's (tests, logs)
        self._streams = {n: _Stream(n, mid, config.stream_rates.get(n, rate))
                         for n, (mid, rate) in STREAMS.items()}
        self._texts: collections.deque = collections.deque(maxlen=100)
        self._text_id = 0
        self._param_queue: collections.deque = collections.deque()
        self.uploader = mp.MissionUploader(config.limits, config.mission_retry_s,
                                           config.mission_max_tries)
        self._downloads: dict[tuple, tuple[float, tuple[MissionItem, ...]]] = {}
        self._now = 0.0
        self._t_boot: float | None = None
        self._t_armed = 0.0
        self._t_armed_state = 0.0
        self._last_gcs_hb = -math.inf
        self._reached = -1
        self._mission_started = False
        self._intended: int | None = None            # the mode last asked for (CURRENT_MODE)
        self._mode_changed = False
        self._home_changed = False
        self._standard_links: set[int] = set()       # links that use the standard-modes protocol
        self._low_volt_since: dict[str, float] = {}  # battery level -> state time below it
        self._energy_j = 0.0                         # V I integrated over the monitor's readings
        self._power_t: float | None = None
        self._cmd_handlers = {
            mav.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            mav.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mav.MAV_CMD_MISSION_START: self._cmd_mission_start,
            mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._cmd_rtl,
            mav.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_version,
            mav.MAV_CMD_GET_HOME_POSITION: self._cmd_get_home,        # MAVProxy asks each second
            mav.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_interval,
            mav.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_interval,
            mav.MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_current,
            mav.MAV_CMD_DO_SET_STANDARD_MODE: self._cmd_set_standard_mode,
            mav.MAV_CMD_REQUEST_PROTOCOL_VERSION: self._cmd_request_protocol,
            mav.MAV_CMD_DO_SET_HOME: self._cmd_set_home,
        }
        self._handlers = {
            "HEARTBEAT": self._on_heartbeat, "COMMAND_LONG": self._on_command,
            "COMMAND_INT": self._on_command, "SET_MODE": self._on_set_mode,
            "MISSION_COUNT": self._on_mission_count, "MISSION_ITEM_INT": self._on_mission_item,
            "MISSION_ITEM": self._on_mission_item, "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_mission_request,
            "MISSION_REQUEST": self._on_mission_request, "MISSION_ACK": self._on_mission_ack,
            "MISSION_CLEAR_ALL": self._on_clear_all,
            "MISSION_SET_CURRENT": self._on_set_current,
            "PARAM_REQUEST_LIST": self._on_param_list, "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set, "TIMESYNC": self._on_timesync,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_position_target,
        }

    # ---- links ------------------------------------------------------------------------------
    @staticmethod
    def link_urls(cfg: MavlinkConfig) -> list[str]:
        """Every link's URL: ``url``, then ``links``, then each peer as a udpout link."""
        return [cfg.url, *cfg.links, *(f"udpout:{h}:{p}" for h, p in cfg.peers)]

    @classmethod
    def _open(cls, cfg: MavlinkConfig, guard: SigningGuard | None, totals) -> list[Link]:
        """All addresses are checked before any socket is opened (ValueError, one line)."""
        addrs = [parse_link_url(u, cfg.allow_remote) for u in cls.link_urls(cfg)]
        if len(addrs) > 255:
            raise ValueError("at most 255 MAVLink links (one signing link id each)")
        links: list[Link] = []
        try:
            for i, a in enumerate(addrs):
                links.append(Link(i, a, cfg.sysid, cfg.compid, guard, totals))
        except OSError as exc:
            for ln in links:
                ln.close()
            raise ValueError(f"{addrs[len(links)].url!r}: {exc.strerror or exc}") from None
        return links

    def close(self) -> None:
        for ln in self.links:
            ln.close()

    def __enter__(self) -> "MavlinkVehicle":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _send(self, msg, to: Via | None = None) -> None:
        """To the link and address a request came from, or (``to`` None) on every link."""
        if to is not None:
            self.links[to.link].send(msg, to.addr)
            return
        for ln in self.links:
            ln.send(msg)

    def _send_standard(self, msg) -> None:
        """On the links that use the standard-modes protocol only."""
        for i in sorted(self._standard_links):
            self.links[i].send(msg)

    def clients(self) -> list[tuple[str, tuple[str, int]]]:
        """(link URL, address) of every station heard recently on a udpin link, and the
        destination of every udpout link that has been heard from."""
        return [(ln.url, a) for ln in self.links for a in ln.clients]

    # ---- the control-loop entry -------------------------------------------------------------
    def poll(self, now: float, state: VehicleState | None = None) -> None:
        """Receive (bounded), handle, run timers and failsafes, send what is due. Never
        blocks. ``now`` is a monotonic time in s; ``state`` this tick's snapshot (None: keep
        the last one)."""
        if state is not None:
            self.state = state
            self._integrate_energy(state.power)
        if self._t_boot is None:
            self._t_boot = now
            for i, st in enumerate(self._streams.values()):   # spread the streams over ticks
                st.due = now + (0.0 if st.name == "HEARTBEAT" else 0.013 * i)
        self._now = now
        if self.guard is not None:                           # the local signing timestamp
            self.guard.advance(signing_timestamp(self.wall_clock()))
            for ln in self.links:
                ln.mav.sync_timestamp()
        for ln in self.links:
            for _ in range(self.cfg.max_rx_per_poll):
                got = ln.recv()
                if got is None:
                    break
                self._on_datagram(now, ln, *got)
            else:
                self.counters["rx_budget_hits"] += 1        # more may be waiting: next tick
        self._expire(now)
        up = self.uploader.active
        if up is not None:
            self._upload_result(self.uploader.poll(now), up.addr)
        self._failsafes(now)
        self._item_reached()
        if self._mode_changed:
            self._mode_changed = False
            self._send_standard(self._current_mode())
        if self._home_changed:
            self._home_changed = False
            self._send(self._home_position())
        self._send_streams(now)
        self._send_params()
        self._send_texts()

    def report(self, text: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        """Queue an event for the ground station (STATUSTEXT; long texts are chunked)."""
        self._texts.append((severity, text))

    def stats(self) -> dict:
        """Counters (received, malformed, refused by signing, sent, errors, ...), and each
        link's own under ``links``."""
        out: dict = dict(self.counters)
        out["links"] = [ln.stats() for ln in self.links]
        out["mission_upload_abandoned"] = self.uploader.n_abandoned
        out["mission_upload_rejected"] = self.uploader.n_rejected
        return out

    def stream_interval(self, name: str) -> float | None:
        return self._streams[name].interval

    # ---- receiving --------------------------------------------------------------------------
    def _on_datagram(self, now: float, link: Link, data: bytes, addr) -> None:
        self.counters["rx_datagrams"] += 1
        link.counters["rx_datagrams"] += 1
        if self.guard is not None and data[:1] == b"\xfe":    # MAVLink 1 cannot be signed
            self.counters["mavlink1_refused"] += 1
            return
        try:
            msgs = link.parse(data)                          # one datagram each
        except Exception:
            self.counters["bad_data"] += 1
            return
        for msg in msgs:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                if "signature" not in getattr(msg, "reason", ""):   # those: the guard
                    self.counters["bad_data"] += 1
                continue
            if kind == "UNKNOWN" or kind.startswith("UNKNOWN_"):
                self.counters["unknown_msgs"] += 1
                continue
            if msg.get_srcSystem() == self.cfg.sysid and msg.get_srcComponent() == self.cfg.compid:
                self.counters["own_echo"] += 1
                continue
            self.counters["rx_msgs"] += 1
            link.clients[addr] = now
            h = self._handlers.get(kind)
            if h is None:
                self.counters["unhandled_msgs"] += 1
                continue
            ts = getattr(msg, "target_system", 0)
            tc = getattr(msg, "target_component", 0)
            if kind != "HEARTBEAT" and (ts not in (0, self.cfg.sysid)
                                        or tc not in (0, self.cfg.compid)):
                self.counters["not_for_us"] += 1
                continue
            try:
                h(msg, Via(link.index, addr))
            except Exception as exc:                         # never into the control loop
                self.counters["handler_errors"] += 1
                self.report(f"internal error on {kind}: {type(exc).__name__}",
                            mav.MAV_SEVERITY_ERROR)

    def _expire(self, now: float) -> None:
        for ln in self.links:
            ln.expire(now, self.cfg.client_timeout)
        for key in [k for k, (t, _) in self._downloads.items() if now - t > 10.0]:
            del self._downloads[key]

    @staticmethod
    def _src(msg) -> tuple[int, int]:
        return msg.get_srcSystem(), msg.get_srcComponent()

    # ---- heartbeat, time --------------------------------------------------------------------
    def _on_heartbeat(self, msg, via) -> None:
        if msg.type == mav.MAV_TYPE_GCS:
            self._last_gcs_hb = self._now

    def _on_timesync(self, msg, via) -> None:
        if msg.tc1 == 0:                                     # a request: answer with our time
            self._send(mav.MAVLink_timesync_message(int(self._now * 1e9), msg.ts1), via)

    def _vehicle_time(self) -> float:
        """s on the vehicle's clock: its control time (simulation time, lockstep or realtime;
        what SITL stamps), else the time since the first poll."""
        if self.state is not None and math.isfinite(self.state.t):
            return float(self.state.t)
        return self._now - (self._t_boot or 0.0)

    def _boot_ms(self) -> int:
        return int(self._vehicle_time() * 1000) & 0xFFFFFFFF

    # ---- commands ---------------------------------------------------------------------------
    def _on_command(self, msg, via) -> None:
        if msg.get_type() == "COMMAND_INT":
            x, y = float(msg.x), float(msg.y)
            if msg.frame in mp.POSITION_FRAMES:              # degrees * 1e7 on the wire
                x, y = x * 1e-7, y * 1e-7
            p = [msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z]
        else:
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                 msg.param7]
        h = self._cmd_handlers.get(msg.command)
        after: list = []
        if h is None:
            result = mav.MAV_RESULT_UNSUPPORTED
            self.counters["unsupported_commands"] += 1
        else:
            result, after = h(p, via)
        sysid, compid = self._src(msg)
        self._send(mav.MAVLink_command_ack_message(msg.command, result, 0, 0, sysid, compid),
                   via)
        for m in after:
            self._send(m, via)

    def _on_set_mode(self, msg, via) -> None:
        result = self._set_mode(msg.base_mode, msg.custom_mode, 0)
        sysid, compid = self._src(msg)
        self._send(mav.MAVLink_command_ack_message(mav.MAVLINK_MSG_ID_SET_MODE, result, 0, 0,
                                                   sysid, compid), via)

    def _prearm_failures(self) -> list[str]:
        s = self.state
        if s is None:
            return ["no vehicle state yet"]
        out = []
        if not s.observer_converged:
            out.append("observer not converged")
        alive = {"ins": s.ins_alive, "depth": s.depth_alive, "beacon": s.beacon_alive}
        out += [f"no {k}" for k in self.cfg.prearm_sensors if not alive.get(k, False)]
        if self.cfg.battery_capacity_ah is not None:
            if s.power is None:
                out.append("no battery monitor reading")
            elif self._battery_levels(s.power)["battery_critical"]:
                out.append("battery critical")
        return out

    def _cmd_arm(self, p, via):
        if p[0] == 0.0:
            if self.commands.armed:
                self.commands.armed = False
                self.commands.failsafes = {}
                self.report("Disarmed")
            return mav.MAV_RESULT_ACCEPTED, []
        if p[0] != 1.0:
            return mav.MAV_RESULT_DENIED, []
        if self.commands.armed:
            return mav.MAV_RESULT_ACCEPTED, []
        fails = self._prearm_failures() if p[1] != FORCE_ARM_MAGIC else []
        if fails:
            self.report("PreArm: " + ", ".join(fails), mav.MAV_SEVERITY_CRITICAL)
            return mav.MAV_RESULT_DENIED, []
        self.commands.armed = True
        self._t_armed = self._now
        self._t_armed_state = self.state.t if self.state is not None else 0.0
        self.report("Armed" + (" (forced)" if p[1] == FORCE_ARM_MAGIC else ""))
        return mav.MAV_RESULT_ACCEPTED, []

    def _mode_from(self, base: float, custom: float, sub: float) -> int | None:
        base_i = int(base) if math.isfinite(base) else 0
        custom_i = int(custom) if math.isfinite(custom) else -1
        sub_i = int(sub) if math.isfinite(sub) else 0
        if base_i & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if custom_i == 4 and sub_i:                  # PX4 AUTO main mode with a sub-mode
                return {4: MODES["AUTO"], 3: MODES["POSHOLD"], 5: MODES["SURFACE"]}.get(sub_i)
            return custom_i if custom_i in MODE_NAMES else None
        for flag, mode in ((mav.MAV_MODE_FLAG_AUTO_ENABLED, "AUTO"),
                           (mav.MAV_MODE_FLAG_GUIDED_ENABLED, "GUIDED"),
                           (mav.MAV_MODE_FLAG_STABILIZE_ENABLED, "STABILIZE"),
                           (mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED, "MANUAL")):
            if base_i & flag:
                return MODES[mode]
        return None

    def _set_mode(self, base, custom, sub) -> int:
        mode = self._mode_from(base, custom, sub)
        if mode is None:
            self.report(f"mode change refused: unknown mode {custom:g} (base {base:g}, "
                        f"sub {sub:g})", mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_DENIED
        return self._request_mode(mode)

    def _request_mode(self, mode: int) -> int:
        """A mode change a ground station asked for (it becomes the intended mode)."""
        if mode == MODES["AUTO"] and not self.commands.mission:
            self.report("mode change refused: AUTO needs a mission", mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_DENIED
        self._intended = mode
        self._enter_mode(mode)
        return mav.MAV_RESULT_ACCEPTED

    def _enter_mode(self, mode: int) -> None:
        """Any mode change (a request, a failsafe, the mission ending); CURRENT_MODE goes out
        in the same poll, after the command's ACK."""
        if mode != self.commands.mode:
            self.commands.mode = mode
            self.report(f"Mode {MODE_NAMES[mode]}")
            if mode == MODES["AUTO"] and self.commands.armed:
                self._mission_started = True
            self._mode_changed = True

    def _cmd_set_mode(self, p, via):
        return self._set_mode(p[0], p[1], p[2]), []

    def _cmd_set_standard_mode(self, p, via):
        """MAV_CMD_DO_SET_STANDARD_MODE: a standard mode this vehicle has, else FAILED (as
        the standard says)."""
        self._standard_links.add(via.link)
        std = int(p[0]) if math.isfinite(p[0]) and p[0] == int(p[0]) else -1
        names = [n for n, v in STANDARD_MODES.items()
                 if v == std and v != mav.MAV_STANDARD_MODE_NON_STANDARD]
        if not names:
            self.report(f"standard mode {p[0]:g} not supported", mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_FAILED, []
        return self._request_mode(MODES[names[0]]), []

    def _cmd_mission_start(self, p, via):
        n = len(self.commands.mission)
        if n == 0:
            self.report("mission start refused: no mission", mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_DENIED, []
        first = p[0]
        if math.isfinite(first) and first != 0.0:
            if first != int(first) or not 0 <= first < n:
                return mav.MAV_RESULT_DENIED, []
            self._set_current(int(first))
        self._intended = MODES["AUTO"]
        self._enter_mode(MODES["AUTO"])
        self._mission_started = True
        return mav.MAV_RESULT_ACCEPTED, []

    def _cmd_rtl(self, p, via):
        self._intended = MODES["SURFACE"]
        self._enter_mode(MODES["SURFACE"])
        return mav.MAV_RESULT_ACCEPTED, []

    def _cmd_request_protocol(self, p, via):
        return mav.MAV_RESULT_ACCEPTED, [self._protocol_version()]

    def _cmd_set_home(self, p, via):
        """MAV_CMD_DO_SET_HOME: param1 1 = here (the estimate), 0 = params 5-7 (lat, lon,
        alt); the new home goes to every station at once."""
        if p[0] == 1.0:
            s = self.state
            if s is None or not all(math.isfinite(v) for v in s.eta[:3]):
                return mav.MAV_RESULT_TEMPORARILY_REJECTED, []
            o = self.cfg.origin
            home = pymap3d.ned2geodetic(float(s.eta[0]), float(s.eta[1]), 0.0, o.lat, o.lon, o.alt)
        elif p[0] == 0.0:
            home = (p[4], p[5], p[6])
            if not (all(math.isfinite(v) for v in home) and abs(home[0]) <= 90
                    and abs(home[1]) <= 180 and home[0] != 0.0):
                return mav.MAV_RESULT_DENIED, []
        else:
            return mav.MAV_RESULT_DENIED, []
        c = self.commands
        c.home = (float(home[0]), float(home[1]), float(home[2]))
        c.home_version += 1
        self.report(f"Home set to {c.home[0]:.6f}, {c.home[1]:.6f}")
        self._home_changed = True                    # to everyone, after the ACK
        return mav.MAV_RESULT_ACCEPTED, []

    def _cmd_request_version(self, p, via):
        return mav.MAV_RESULT_ACCEPTED, [self._autopilot_version()]

    def _cmd_request_message(self, p, via):
        mid = int(p[0]) if math.isfinite(p[0]) else -1
        if mid in STANDARD_IDS:
            self._standard_links.add(via.link)
        if mid == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return mav.MAV_RESULT_ACCEPTED, [self._autopilot_version()]
        if mid == mav.MAVLINK_MSG_ID_PROTOCOL_VERSION:
            return mav.MAV_RESULT_ACCEPTED, [self._protocol_version()]
        if mid == mav.MAVLINK_MSG_ID_AVAILABLE_MODES:
            idx = int(p[1]) if math.isfinite(p[1]) and p[1] == int(p[1]) else -1
            if idx == 0:
                return mav.MAV_RESULT_ACCEPTED, [self._available_mode(i)
                                                 for i in range(1, len(MODE_ORDER) + 1)]
            if not 1 <= idx <= len(MODE_ORDER):
                return mav.MAV_RESULT_DENIED, []
            return mav.MAV_RESULT_ACCEPTED, [self._available_mode(idx)]
        name = STREAM_BY_ID.get(mid)
        if name is None or (name == "GPS_RAW_INT" and not self.cfg.gnss) or \
                (name == "BATTERY_STATUS" and self.cfg.battery_capacity_ah is None):
            return mav.MAV_RESULT_DENIED, []                       # not fitted
        msgs = self._build(name)
        if not msgs:
            return mav.MAV_RESULT_TEMPORARILY_REJECTED, []        # no state yet
        return mav.MAV_RESULT_ACCEPTED, msgs

    def _cmd_get_home(self, p, via):
        """MAV_CMD_GET_HOME_POSITION (deprecated): as REQUEST_MESSAGE(HOME_POSITION)."""
        return self._cmd_request_message([float(mav.MAVLINK_MSG_ID_HOME_POSITION)] + list(p[1:]), via)

    def _cmd_set_interval(self, p, via):
        mid = int(p[0]) if math.isfinite(p[0]) else -1
        if mid in STANDARD_IDS:
            self._standard_links.add(via.link)
        name = STREAM_BY_ID.get(mid)
        if name is None or not math.isfinite(p[1]) or p[1] < -1:
            return mav.MAV_RESULT_DENIED, []
        st = self._streams[name]
        if p[1] == 0:
            st.interval = st.default
        elif p[1] == -1:
            st.interval = None
        else:
            st.interval = p[1] * 1e-6
        st.due = self._now
        return mav.MAV_RESULT_ACCEPTED, []

    def _cmd_get_interval(self, p, via):
        mid = int(p[0]) if math.isfinite(p[0]) else -1
        name = STREAM_BY_ID.get(mid)
        if name is None:
            return mav.MAV_RESULT_DENIED, []
        iv = self._streams[name].interval
        return mav.MAV_RESULT_ACCEPTED, [mav.MAVLink_message_interval_message(
            mid, -1 if iv is None else int(round(iv * 1e6)))]

    def _cmd_set_current(self, p, via):
        seq = p[0]
        if not (math.isfinite(seq) and seq == int(seq)
                and 0 <= seq < len(self.commands.mission)):
            return mav.MAV_RESULT_DENIED, []
        self._set_current(int(seq))
        return mav.MAV_RESULT_ACCEPTED, []

    def _autopilot_version(self):
        c = self.cfg
        return mav.MAVLink_autopilot_version_message(
            CAPABILITIES, c.flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            c.sysid, [0] * 18)

    def _protocol_version(self):
        """MAVLink 2 in use; MAVLink 1 is also parsed unless signing is on."""
        return mav.MAVLink_protocol_version_message(
            200, 200 if self.guard is not None else 100, 200, list(spec_hash()),
            list(library_hash()))

    def _available_mode(self, index: int):
        name = MODE_ORDER[index - 1]
        return mav.MAVLink_available_modes_message(len(MODE_ORDER), index, STANDARD_MODES[name],
                                                   MODES[name], 0, name.encode())

    def _current_mode(self):
        c = self.commands
        name = MODE_NAMES.get(c.mode)
        std = STANDARD_MODES.get(name, mav.MAV_STANDARD_MODE_NON_STANDARD) if name else 0
        intended = self._intended if self._intended is not None else c.mode
        return mav.MAVLink_current_mode_message(std, c.mode, intended)

    def _home_position(self):
        o = self.cfg.origin
        lat, lon, alt = self.commands.home or (o.lat, o.lon, o.alt)
        n, e, d = pymap3d.geodetic2ned(lat, lon, alt, o.lat, o.lon, o.alt)
        return mav.MAVLink_home_position_message(
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)),
            float(n), float(e), float(d), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            int(self._vehicle_time() * 1e6))

    # ---- guided -----------------------------------------------------------------------------
    def _on_position_target(self, msg, via) -> None:
        if msg.coordinate_frame != mav.MAV_FRAME_LOCAL_NED or msg.type_mask & 0b111:
            self.counters["guided_rejected"] += 1
            return
        if self.commands.mode != MODES["GUIDED"]:
            self.counters["guided_ignored"] += 1          # ArduSub: only in GUIDED
            return
        xyz = (msg.x, msg.y, msg.z)
        if not all(math.isfinite(v) for v in xyz) or msg.z < -self.cfg.limits.max_alt \
                or msg.z > self.cfg.limits.max_depth:
            self.counters["guided_rejected"] += 1
            return
        yaw = msg.yaw if not msg.type_mask & 1024 and math.isfinite(msg.yaw) else math.nan
        self.commands.guided_target = GuidedTarget(*xyz, yaw, self._now)

    # ---- mission ----------------------------------------------------------------------------
    def _upload_result(self, r: mp.UploadResult, via) -> None:
        if r.mission is not None:                 # before the ACK: the GCS may act on it
            self._replace_mission(r.mission)
        for m in r.send:
            self._send(m, via)
        if r.text:
            self.report(r.text, mav.MAV_SEVERITY_WARNING)

    def _replace_mission(self, items: tuple[MissionItem, ...]) -> None:
        c = self.commands
        c.mission = items
        c.mission_version += 1
        c.mission_current = 0
        c.current_version += 1
        self._mission_started = False
        if not items and c.mode == MODES["AUTO"]:
            self._enter_mode(MODES["POSHOLD"])
        self.report(f"Mission: {len(items)} items")

    def _set_current(self, seq: int) -> None:
        self.commands.mission_current = seq
        self.commands.current_version += 1
        self._send(self._mission_current(seq))

    def _on_mission_count(self, msg, via) -> None:
        src = self._src(msg)
        if msg.mission_type != mav.MAV_MISSION_TYPE_MISSION:
            self._send(mp.ack(src, mav.MAV_MISSION_UNSUPPORTED, msg.mission_type), via)
            return
        self._upload_result(self.uploader.on_count(self._now, src, via, msg.count), via)

    def _on_mission_item(self, msg, via) -> None:
        if msg.mission_type != mav.MAV_MISSION_TYPE_MISSION:
            return
        item = (mp.item_from_int(msg) if msg.get_type() == "MISSION_ITEM_INT"
                else mp.item_from_float(msg))
        self._upload_result(self.uploader.on_item(self._now, self._src(msg), item), via)

    def _on_mission_ack(self, msg, via) -> None:
        # the end of a download, or a GCS cancelling its own upload
        src = self._src(msg)
        self._downloads.pop(src, None)
        if msg.type != mav.MAV_MISSION_ACCEPTED and self.uploader.cancel(src):
            self.report("mission upload cancelled by the GCS; old mission kept",
                        mav.MAV_SEVERITY_WARNING)

    def _on_request_list(self, msg, via) -> None:
        src = self._src(msg)
        if msg.mission_type != mav.MAV_MISSION_TYPE_MISSION:
            self._send(mp.ack(src, mav.MAV_MISSION_UNSUPPORTED, msg.mission_type), via)
            return
        snap = self.commands.mission
        self._downloads[src] = (self._now, snap)
        self._send(mav.MAVLink_mission_count_message(src[0], src[1], len(snap),
                                                     mav.MAV_MISSION_TYPE_MISSION), via)

    def _on_mission_request(self, msg, via) -> None:
        src = self._src(msg)
        if msg.mission_type != mav.MAV_MISSION_TYPE_MISSION:
            self._send(mp.ack(src, mav.MAV_MISSION_UNSUPPORTED, msg.mission_type), via)
            return
        t, snap = self._downloads.get(src, (self._now, self.commands.mission))
        self._downloads[src] = (self._now, snap)
        if not 0 <= msg.seq < len(snap):
            self._send(mp.ack(src, mav.MAV_MISSION_INVALID_SEQUENCE), via)
            return
        self._send(mp.item_int_message(snap[msg.seq], src), via)

    def _on_clear_all(self, msg, via) -> None:
        src = self._src(msg)
        if msg.mission_type not in (mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_ALL):
            self._send(mp.ack(src, mav.MAV_MISSION_UNSUPPORTED, msg.mission_type), via)
            return
        self.uploader.cancel()
        self._replace_mission(())
        self._send(mp.ack(src, mav.MAV_MISSION_ACCEPTED, msg.mission_type), via)

    def _on_set_current(self, msg, via) -> None:
        if 0 <= msg.seq < len(self.commands.mission):
            self._set_current(msg.seq)
        else:
            self.report(f"mission set current refused: no item {msg.seq}",
                        mav.MAV_SEVERITY_WARNING)

    def _item_reached(self) -> None:
        s = self.state
        if s is None or s.reached_seq == self._reached:
            return
        prev, self._reached = self._reached, s.reached_seq
        if s.reached_seq >= 0:                               # and the DO_* items after it
            mission = self.commands.mission
            # every item since the last one reported (a poll may come after two were reached)
            first = mp.done_through(mission, prev) + 1 if 0 <= prev < s.reached_seq else s.reached_seq
            for seq in range(first, mp.done_through(mission, s.reached_seq) + 1):
                self._send(mav.MAVLink_mission_item_reached_message(seq))

    # ---- parameters -------------------------------------------------------------------------
    def _param_value(self, name: str) -> mav.MAVLink_message:
        return mav.MAVLink_param_value_message(name.encode(), self.params[name],
                                               mav.MAV_PARAM_TYPE_REAL32, len(self.params),
                                               self.params.index(name))

    def _on_param_list(self, msg, via) -> None:
        self._param_queue = collections.deque(
            [q for q in self._param_queue if q[0] != via])
        self._param_queue.extend((via, n) for n in self.params.names())

    def _on_param_read(self, msg, via) -> None:
        name = self.params.name_at(msg.param_index) if msg.param_index >= 0 else msg.param_id
        if name is None or name not in self.params:
            self.report(f"unknown parameter {msg.param_id or msg.param_index}",
                        mav.MAV_SEVERITY_WARNING)
            return
        self._send(self._param_value(name), via)

    def _on_param_set(self, msg, via) -> None:
        name = msg.param_id
        if name not in self.params:
            self.report(f"unknown parameter {name}", mav.MAV_SEVERITY_WARNING)
            return
        ok = msg.param_type == mav.MAV_PARAM_TYPE_REAL32 and self.params.set(name,
                                                                             msg.param_value)
        if ok:
            self._send(self._param_value(name))                 # to everyone: it changed
        else:
            s = self.params.spec(name)
            self.report(f"{name} = {msg.param_value:g} refused: range [{s.min:g}, {s.max:g}]"
                        if msg.param_type == mav.MAV_PARAM_TYPE_REAL32 else
                        f"{name}: only MAV_PARAM_TYPE_REAL32 is accepted",
                        mav.MAV_SEVERITY_WARNING)
            self._send(self._param_value(name), via)           # the unchanged value

    def _send_params(self) -> None:
        for _ in range(min(self.cfg.max_params_per_poll, len(self._param_queue))):
            via, name = self._param_queue.popleft()
            self._send(self._param_value(name), via)

    # ---- battery ----------------------------------------------------------------------------
    def _integrate_energy(self, pw: PowerSample | None) -> None:
        """Energy drawn, from the monitor's readings (V I, held between readings)."""
        if pw is None or pw.t_meas == self._power_t:
            return
        if self._power_t is not None and math.isfinite(pw.voltage * pw.current):
            self._energy_j += pw.voltage * pw.current * max(pw.t_meas - self._power_t, 0.0)
        self._power_t = pw.t_meas

    def _battery_levels(self, pw: PowerSample) -> dict[str, bool]:
        """Whether each battery level is reached now: remaining mAh at or below the level,
        or the voltage below its level (non-zero) for ``FS_BATT_TIMER`` s of state time."""
        p = self.params
        left = p["BATT_CAPACITY"] - 1000.0 * pw.consumed_ah
        out = {}
        for name, tag in (("battery_low", "LOW"), ("battery_critical", "CRT")):
            mah, volt = p[f"FS_BATT_{tag}_MAH"], p[f"FS_BATT_{tag}_VOLT"]
            if volt > 0.0 and pw.voltage < volt:
                since = self._low_volt_since.setdefault(name, pw.t_meas)
            else:
                self._low_volt_since.pop(name, None)
                since = math.inf
            out[name] = left <= mah or pw.t_meas - since >= p["FS_BATT_TIMER"]
        return out

    def _charge_state(self) -> int:
        fs = self.commands.failsafes
        if "battery_critical" in fs:
            return mav.MAV_BATTERY_CHARGE_STATE_CRITICAL
        if "battery_low" in fs:
            return mav.MAV_BATTERY_CHARGE_STATE_LOW
        return mav.MAV_BATTERY_CHARGE_STATE_OK

    # ---- failsafes --------------------------------------------------------------------------
    def _failsafe_conditions(self, now: float) -> dict[str, bool]:
        s, p = self.state, self.params
        gcs = now - max(self._last_gcs_hb, self._t_armed) > p["FS_GCS_TIMEOUT"]
        if s is None:
            return {"gcs": gcs, "sensor": True, "beacon": True}
        t_fix = s.last_beacon_fix if math.isfinite(s.last_beacon_fix) else self._t_armed_state
        out = {"gcs": gcs, "sensor": not (s.ins_alive and s.depth_alive),
               "beacon": s.t - t_fix > p["FS_BCN_TIMEOUT"]}
        if self.cfg.battery_capacity_ah is not None and s.power is not None:
            out.update(self._battery_levels(s.power))
        return out

    def _failsafes(self, now: float) -> None:
        c = self.commands
        if not c.armed:
            return
        for name, on in self._failsafe_conditions(now).items():
            if on and name not in c.failsafes:
                action = int(round(self.params[FAILSAFE_ACT[name]]))
                c.failsafes[name] = action
                self.report(f"Failsafe: {FAILSAFE_TEXT[name]}: {FS_ACTION_NAMES[action]}",
                            mav.MAV_SEVERITY_CRITICAL)
                mode = FS_ACTION_MODE.get(action)
                if mode is not None and not (mode == MODES["POSHOLD"]
                                             and c.mode == MODES["SURFACE"]):
                    self._enter_mode(mode)
            elif not on and name in c.failsafes and name not in BATTERY_LATCHED:
                del c.failsafes[name]
                self.report(f"Failsafe cleared: {FAILSAFE_TEXT[name]}", mav.MAV_SEVERITY_NOTICE)

    # ---- telemetry --------------------------------------------------------------------------
    def _send_streams(self, now: float) -> None:
        for st in self._streams.values():
            if st.interval is None or now < st.due:
                continue
            for m in self._build(st.name):
                if st.name in STANDARD_STREAMS:
                    self._send_standard(m)
                else:
                    self._send(m)
            st.due += st.interval
            if st.due <= now:                                # late (or first): no burst
                st.due = now + st.interval

    def _send_texts(self) -> None:
        for _ in range(min(self.cfg.max_texts_per_poll, len(self._texts))):
            sev, text = self._texts.popleft()
            raw = text.encode("utf-8", "replace")
            if len(raw) <= 50:
                self._send(mav.MAVLink_statustext_message(sev, raw, 0, 0))
                continue
            self._text_id = self._text_id % 65535 + 1
            chunks = [raw[i:i + 50] for i in range(0, len(raw), 50)][:255]
            for k, ch in enumerate(chunks):
                self._send(mav.MAVLink_statustext_message(sev, ch, self._text_id, k))

    def _heartbeat(self):
        c = self.commands
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if c.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        name = MODE_NAMES.get(c.mode, "")
        if name != "MANUAL":
            base |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if name in ("MANUAL", "STABILIZE", "ALT_HOLD", "POSHOLD"):
            base |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if name in ("GUIDED", "AUTO"):
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if name == "AUTO":
            base |= mav.MAV_MODE_FLAG_AUTO_ENABLED
        if self.state is None:
            status = mav.MAV_STATE_BOOT
        elif c.armed and c.failsafes:
            status = mav.MAV_STATE_CRITICAL
        elif c.armed:
            status = mav.MAV_STATE_ACTIVE
        else:
            status = mav.MAV_STATE_STANDBY
        return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_GENERIC,
                                             base, c.mode, status, 3)

    def sensor_bits(self) -> int:
        """The sensors fitted (SYS_STATUS present)."""
        bits = BASE_BITS
        if self.cfg.gnss:
            bits |= GPS_BIT
        if self.cfg.battery_capacity_ah is not None:
            bits |= BATTERY_BIT
        return bits

    def enabled_bits(self) -> int:
        """The sensors in use (SYS_STATUS enabled): all fitted ones, except the GNSS receiver
        while the depth sensor says the antenna is under water (it cannot work there, so it is
        not an error; QGC lists it as disabled, not unhealthy)."""
        bits = self.sensor_bits()
        s = self.state
        if s is not None and not s.gnss_alive and not s.depth <= GNSS_SKY_DEPTH:
            bits &= ~GPS_BIT
        return bits

    def _health(self) -> int:
        s = self.state
        bits = self.sensor_bits()
        if s is None:
            return 0
        if not s.ins_alive:
            bits &= ~INS_BITS
        if not s.depth_alive:
            bits &= ~DEPTH_BIT
        if not s.gnss_alive:                 # no fix: under water (or not yet acquired)
            bits &= ~GPS_BIT
        if s.power is None or any(k in self.commands.failsafes for k in BATTERY_LATCHED):
            bits &= ~BATTERY_BIT
        if not s.observer_converged:
            bits &= ~OBSERVER_BIT
        if self._prearm_failures():
            bits &= ~PREARM_BIT
        return bits

    def _battery_fields(self) -> tuple[int, int, int]:
        """SYS_STATUS voltage_battery (mV), current_battery (cA), battery_remaining (%):
        unknown (UINT16_MAX, -1, -1) without a reading."""
        pw = self.state.power if self.state is not None else None
        if pw is None:
            return UINT16_MAX, -1, -1
        return (_clip_int(pw.voltage * 1000, 0, UINT16_MAX - 1), _clip_int(pw.current * 100, 0, 32767),
                _clip_int(pw.remaining * 100, 0, 100))

    def _sys_status(self):
        n = self.counters
        enabled = self.enabled_bits()
        return mav.MAVLink_sys_status_message(
            self.sensor_bits(), enabled, self._health() & enabled, 0, *self._battery_fields(), 0,
            min(n["bad_data"], 0xFFFF), min(n["signing_rejected"], 0xFFFF),
            min(n["handler_errors"], 0xFFFF), min(n["tx_errors"], 0xFFFF),
            min(n["bad_signature"] + n["replayed"] + n["stale_stream"], 0xFFFF))

    def _gps_raw(self):
        """The receiver's last fix while fixes arrive (3D fix), else no fix (at the last
        position known, as receivers report). Accuracy from the fix's stated sigma: h_acc,
        and eph as the HDOP that sigma means at ``UERE_M``."""
        s = self.state
        fix = s.gnss
        if fix is None:
            return mav.MAVLink_gps_raw_int_message(int(self._vehicle_time() * 1e6),
                                                   mav.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, UINT16_MAX,
                                                   UINT16_MAX, UINT16_MAX, UINT16_MAX, 255)
        o = self.cfg.origin
        lat, lon, _ = pymap3d.ned2geodetic(float(fix.position[0]), float(fix.position[1]), 0.0,
                                           o.lat, o.lon, o.alt)
        kind = mav.GPS_FIX_TYPE_3D_FIX if s.gnss_alive else mav.GPS_FIX_TYPE_NO_FIX
        return mav.MAVLink_gps_raw_int_message(
            int(fix.t_meas * 1e6), kind, _clip_int(lat * 1e7, -900000000, 900000000),
            _clip_int(lon * 1e7, -1800000000, 1800000000), _clip_int(o.alt * 1e3, -2**31, 2**31 - 1),
            _clip_int(100 * fix.sigma / UERE_M, 0, UINT16_MAX - 1), UINT16_MAX, UINT16_MAX,
            UINT16_MAX, 255, 0,
            _clip_int(fix.sigma * 1000, 0, 2**32 - 1), 0, 0, 0, 0)

    def _battery_status(self):
        """BATTERY_STATUS of the one battery: total voltage in cell 0 (cells not measured),
        current, charge and energy drawn, remaining, charge state."""
        pw = self.state.power
        cells = [_clip_int(pw.voltage * 1000, 0, UINT16_MAX - 1)] + [UINT16_MAX] * 9
        left_s = 0
        if pw.current > 0.0 and self.cfg.battery_capacity_ah is not None:
            left_s = _clip_int(3600.0 * (self.cfg.battery_capacity_ah - pw.consumed_ah)
                               / pw.current, 0, 2**31 - 1)
        return mav.MAVLink_battery_status_message(
            0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LION, 32767, cells,
            _clip_int(pw.current * 100, 0, 32767), _clip_int(pw.consumed_ah * 1000, 0, 2**31 - 1),
            _clip_int(self._energy_j / 100.0, 0, 2**31 - 1), _clip_int(pw.remaining * 100, 0, 100),
            left_s, self._charge_state(), [0] * 4, 0, 0)

    def _mission_current(self, seq: int | None = None):
        c, s = self.commands, self.state
        n = len(c.mission)
        if seq is None:
            seq = s.mission_seq if s is not None else c.mission_current
        auto = c.mode == MODES["AUTO"]
        if n == 0:
            ms = mav.MISSION_STATE_NO_MISSION
        elif self._mission_started and s is not None and \
                mp.done_through(c.mission, s.reached_seq) >= n - 1:
            ms = mav.MISSION_STATE_COMPLETE
        elif auto and c.armed:
            ms = mav.MISSION_STATE_ACTIVE
        elif self._mission_started:
            ms = mav.MISSION_STATE_PAUSED
        else:
            ms = mav.MISSION_STATE_NOT_STARTED
        return mav.MAVLink_mission_current_message(_clip_int(seq, 0, 0xFFFF), n, ms,
                                                   1 if auto else 2)

    def _build(self, name: str) -> list:
        """The messages of one stream now ([] if they need a state and there is none)."""
        if name == "HEARTBEAT":
            return [self._heartbeat()]
        if name == "SYS_STATUS":
            return [self._sys_status()]
        if name == "SYSTEM_TIME":
            return [mav.MAVLink_system_time_message(int(self.wall_clock() * 1e6),
                                                    self._boot_ms())]
        if name == "MISSION_CURRENT":
            return [self._mission_current()]
        if name == "HOME_POSITION":
            return [self._home_position()]
        if name == "CURRENT_MODE":
            return [self._current_mode()]
        if name == "AVAILABLE_MODES_MONITOR":
            return [mav.MAVLink_available_modes_monitor_message(0)]   # the set never changes
        s = self.state
        if s is None:
            return []
        if name == "GPS_RAW_INT":
            return [self._gps_raw()] if self.cfg.gnss else []
        if name == "BATTERY_STATUS":
            return [self._battery_status()] if s.power is not None else []
        ms = self._boot_ms()
        eta, nu = s.eta, s.nu
        if name == "ATTITUDE":
            return [mav.MAVLink_attitude_message(ms, eta[3], eta[4], eta[5], nu[3], nu[4],
                                                 nu[5])]
        if name == "NAMED_VALUE_FLOAT":
            vals = [("H_s", s.H_s), ("loop_hz", s.loop_hz), ("late_p99", s.late_p99_ms),
                    ("overruns", float(s.overruns)),
                    ("t_sim", float(s.t))]          # the run's clock (scripted ground events)
            if s.theta_hat is not None:
                vals += [(f"theta{i}", float(v)) for i, v in
                         enumerate(np.ravel(s.theta_hat)[:16])]
            return [mav.MAVLink_named_value_float_message(ms, k.encode(), v) for k, v in vals]
        if name == "SCALED_PRESSURE":
            if not math.isfinite(s.depth):
                return []
            return [mav.MAVLink_scaled_pressure_message(
                ms, pressure_hpa(s.depth), RHO_SEAWATER * G0 * s.depth / 100.0, 0, 0)]
        if name == "SERVO_OUTPUT_RAW":
            n = len(s.thrust)
            pwm = [pwm_from_thrust(float(s.thrust[i]), float(s.thrust_min[i]),
                                   float(s.thrust_max[i])) if i < n else 0 for i in range(16)]
            return [mav.MAVLink_servo_output_raw_message(
                int(self._vehicle_time() * 1e6) & 0xFFFFFFFF, 0, *pwm)]
        if name == "POSITION_TARGET_LOCAL_NED":
            r = s.ref_pos
            return [mav.MAVLink_position_target_local_ned_message(
                ms, mav.MAV_FRAME_LOCAL_NED, 2552, r[0], r[1], r[2], 0, 0, 0, 0, 0, 0,
                s.att_d[2], 0)]
        vel = rotation_zyx(eta[3], eta[4], eta[5]) @ nu[:3]
        if name == "LOCAL_POSITION_NED":
            return [mav.MAVLink_local_position_ned_message(ms, eta[0], eta[1], eta[2],
                                                           vel[0], vel[1], vel[2])]
        hdg = math.degrees(eta[5]) % 360.0 if math.isfinite(eta[5]) else 0.0
        if name == "GLOBAL_POSITION_INT":
            o = self.cfg.origin
            lat, lon, h = pymap3d.ned2geodetic(eta[0], eta[1], eta[2], o.lat, o.lon, o.alt)
            return [mav.MAVLink_global_position_int_message(
                ms, _clip_int(lat * 1e7, -900000000, 900000000),
                _clip_int(lon * 1e7, -1800000000, 1800000000),
                _clip_int(h * 1e3, -2**31, 2**31 - 1), _clip_int(-eta[2] * 1e3, -2**31, 2**31 - 1),
                _clip_int(vel[0] * 100, -32768, 32767), _clip_int(vel[1] * 100, -32768, 32767),
                _clip_int(vel[2] * 100, -32768, 32767), _clip_int(hdg * 100, 0, 35999))]
        if name == "VFR_HUD":
            thr = 0
            if len(s.thrust):
                lim = np.where(s.thrust >= 0, s.thrust_max, -s.thrust_min)
                with np.errstate(divide="ignore", invalid="ignore"):
                    thr = _clip_int(100 * float(np.nanmean(np.abs(s.thrust) / lim)), 0, 100)
            return [mav.MAVLink_vfr_hud_message(float(np.linalg.norm(nu[:3])),
                                                float(math.hypot(vel[0], vel[1])),
                                                _clip_int(hdg, 0, 359), thr, -eta[2], -vel[2])]
        if name == "NAV_CONTROLLER_OUTPUT":
            r = s.ref_pos
            dn, de = r[0] - eta[0], r[1] - eta[1]
            brg = math.degrees(math.atan2(de, dn)) if math.isfinite(dn + de) else 0.0
            return [mav.MAVLink_nav_controller_output_message(
                math.degrees(s.att_d[0]), math.degrees(s.att_d[1]),
                _clip_int(math.degrees(s.att_d[2]), -32768, 32767), _clip_int(brg, -32768, 32767),
                _clip_int(math.hypot(dn, de), 0, 0xFFFF), eta[2] - r[2], 0.0, 0.0)]
        return []
