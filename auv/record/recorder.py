"""``Recorder``: one run's MCAP log (and the channels a live Foxglove view serves), written as
the run goes.

    rec = Recorder("runs/x/run.mcap", info=run_info(...), vehicle=VehicleGeometry(...),
                   origin=Origin(41.178, -8.598))
    rec.log_truth(t, position, quaternion, euler, nu, thrust, tau, u, b)   # every plant step
    rec.log_sample(sample)                                                # each sensor sample
    rec.log_estimate(t, eta, nu, fixes_accepted, fixes_rejected)          # every control tick
    rec.log_reference(t, ref_eta, eta_d, path_slip)
    rec.log_command(t, tau_cmd, u_cmd, tau_obs, H_s, theta_hat)
    rec.close(end={...})

The topics, their schemas and encodings are the table of ``auv.record.topics``; times are
simulation time (log_time = t in ns). The recorder owns a ``foxglove.Context`` (or is given
one: a live view starts ``foxglove.start_server(host="127.0.0.1", context=rec.context)`` on
it and gets the same channels). ``path=None`` writes no file (live only).

Cost: the per-tick ``log_*`` methods pack their CDR message by hand (``auv.record.cdr``) and
hand the bytes to the SDK's channel: a few us each (``benchmarks/bench_record.py``). The
viewer topics (``foxglove.*``) are derived here from the truth, estimate and reference at
``view_rate`` (10 Hz of sim time by default), not per tick.

A killed process loses at most its last second: a daemon thread flushes the writer (the MCAP
chunk in progress goes to disk) every ``flush_period_s`` of wall time while messages came in;
``auv.record.reader`` reads a file cut short there up to its last complete chunk.

Bad input never raises from a ``log_*`` method of a running process: a message that cannot be
packed (wrong type or size) is counted in ``dropped`` (per topic) and not written.
"""
from __future__ import annotations

import json
import math
import struct
import threading
from bisect import bisect_left
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import foxglove
import numpy as np
from foxglove import Channel, Context, Schema
from foxglove.channels import GeoJsonChannel, LogChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from auv.vehicle.mission import Origin

from . import cdr
from .topics import SENSOR_MEASUREMENT, TOPICS, VIEW_RATE, sensor_topic
from . import view

_JSON_SCHEMA = json.dumps({"type": "object"}).encode()


@dataclass(frozen=True)
class VehicleGeometry:
    """What the 3D view draws: the hull (a capsule along body x) and the thrusters."""

    length: float                      # m, hull length
    diameter: float                    # m
    thruster_positions: np.ndarray     # (n, 3) m, body frame
    thruster_directions: np.ndarray    # (n, 3) unit vectors, body frame
    f_max: float                       # N, the force drawn as a full-length arrow

    @classmethod
    def of(cls, params) -> "VehicleGeometry":
        """From ``auv.vehicle.model.VehicleParams``."""
        thr = params.thrusters
        return cls(float(params.hull_length), float(params.hull_diameter),
                   np.asarray(thr.positions, float).reshape(-1, 3),
                   np.asarray(thr.directions, float).reshape(-1, 3),
                   float(max(thr.f_max, -thr.f_min, 1e-9)))


def _next(prev: float, t: float, dt: float) -> float:
    """The next view time on the grid prev + k dt (or t + dt after a gap)."""
    nxt = prev + dt
    return nxt if nxt > t else t + dt


def view_indices(t, rate: float) -> list[int]:
    """The rows of times t (increasing) that the per-call ``log_*`` methods would draw the
    viewer topics at, for a view rate (Hz; 0: none)."""
    if not rate > 0:
        return []
    T = np.asarray(t, float).tolist()
    dt, nxt, out, i, n = 1.0 / rate, -math.inf, [], 0, len(T)
    while i < n:                        # the row at or after each next view time
        nxt = _next(nxt, T[i], dt)
        out.append(i)
        i = max(bisect_left(T, nxt, i + 1), i + 1)
    return out


def ns(t: float) -> int:
    """log_time in ns of a simulation time in s (never negative: MCAP times are unsigned)."""
    return int(t * 1e9 + 0.5) if t > 0 else 0


class Recorder:
    """The MCAP writer of one process's (or one batch run's) log; see the module docstring.

    ``info``: the run info (``/run/info``, a JSON object: ``auv report`` needs
    ``t_settle_s``, ``t_metrics_end_s``, ``thrusters.f_min``/``f_max`` for the metrics; see
    ``auv.record.info.run_info``, and ``recorder_for`` for a Recorder set up from a
    scenario), written at ``t0``. ``vehicle`` (for the scene) and
    ``origin`` (for ``/viz/fix`` and ``/viz/mission``) switch those viewer topics on;
    ``view_rate=0`` switches every viewer topic off. ``chunk_size`` is the MCAP chunk target
    (bytes, uncompressed); ``compression`` "lz4", "zstd" or None.

    ``buffer_rows > 0`` (for a process's loop): ``log_truth``, ``log_estimate``,
    ``log_reference`` and ``log_command`` keep their rows (the arrays by reference: do not
    change them in place afterwards) and pack them a block at a time (``pack_rows``: a few
    numpy calls per block instead of a dozen per message) when a topic has ``buffer_rows``
    rows or ``buffer_age_s`` of wall time has passed; then the writer is flushed every
    ``flush_period_s - buffer_age_s``, so a kill still loses at most ``flush_period_s``. The
    messages are the same bytes; within a block, the file holds them topic by topic.
    """

    def __init__(self, path: str | Path | None, *, info: dict | None = None, t0: float = 0.0,
                 vehicle: VehicleGeometry | None = None, origin: Origin | None = None,
                 view_rate: float = VIEW_RATE, flush_period_s: float = 1.0,
                 context: Context | None = None, chunk_size: int = 1 << 20,
                 compression: str | None = "lz4", name: str = "auv",
                 buffer_rows: int = 0, buffer_age_s: float = 0.2) -> None:
        self.context = context if context is not None else Context()
        self.path = None if path is None else Path(path)
        self.name = name
        self.writer = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            comp = {"lz4": MCAPCompression.Lz4, "zstd": MCAPCompression.Zstd, None: None}[compression]
            self.writer = foxglove.open_mcap(
                self.path, allow_overwrite=True, context=self.context,
                writer_options=MCAPWriteOptions(chunk_size=chunk_size, compression=comp,
                                                compression_threads=0))
        self.vehicle = vehicle
        self.origin = origin
        self.counts: dict[str, int] = {}
        self.dropped: dict[str, int] = {}
        self._ch: dict[str, Any] = {}
        self._log: dict[str, Any] = {}         # topic -> the channel's raw log(bytes, time, sink)
        for name, tp in TOPICS.items():
            if tp.encoding == "cdr":
                ch = Channel(name, schema=Schema(name=tp.schema, encoding="ros2msg",
                                                 data=tp.ros2msg().encode()),
                             message_encoding="cdr", context=self.context)
            elif tp.encoding == "json":
                ch = Channel(name, schema=Schema(name=tp.schema, encoding="jsonschema",
                                                 data=_JSON_SCHEMA),
                             message_encoding="json", context=self.context)
            else:
                continue
            self._ch[name] = ch
            self._log[name] = _raw_log(ch)
        self.view_rate = float(view_rate)
        self._view_dt = 1.0 / view_rate if view_rate > 0 else math.inf
        self._next_view = {"truth": -math.inf, "estimate": -math.inf, "reference": -math.inf}
        self._fox: dict[str, Any] = {}
        self._pb: dict[str, Any] = {}          # viewer topic -> raw log of protobuf bytes
        if view_rate > 0:
            if origin is not None:
                self._fox["/viz/mission"] = GeoJsonChannel("/viz/mission", context=self.context)
            for topic, schema in view.SCHEMAS.items():     # the SDK's schemas, our bytes
                if topic == "/viz/fix" and origin is None:
                    continue
                ch = Channel(topic, schema=schema, message_encoding="protobuf",
                             context=self.context)
                self._fox[topic] = ch
                self._pb[topic] = _raw_log(ch)
        self._fox["/log"] = LogChannel("/log", context=self.context)
        self._scene = view.Scene(vehicle) if (vehicle is not None and "/viz/scene" in self._fox) else None
        self._geo = view.Geodetic(origin) if "/viz/fix" in self._fox else None
        self._closed = False
        self._dirty = False
        self._lock = threading.Lock()           # the flusher vs close()
        self._stop = threading.Event()
        self._flusher = None
        self.buffer_rows = int(buffer_rows)
        self._rows: dict[str, list] = {tp: [] for tp in _BUFFERED} if buffer_rows > 0 else {}
        self._pack_due = False
        age = min(buffer_age_s, 0.5 * flush_period_s) if buffer_rows > 0 else 0.0
        if (self.writer is not None and flush_period_s > 0) or buffer_rows > 0:
            self._flusher = threading.Thread(target=self._flush_loop,
                                             args=(max(flush_period_s - age, 0.05), age),
                                             name="mcap-flush", daemon=True)
            self._flusher.start()
        if info is not None:
            self.log_info(t0, info)

    # ------------------------------------------------------------------ core of every log
    def _put(self, topic: str, t: float, payload: bytes) -> None:
        self._log[topic](payload, ns(t), None)
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self._dirty = True

    def put(self, topic: str, t: float, payload: bytes) -> None:
        """Log a message already packed (``pack_rows``) on a cdr or json topic at time t."""
        self._put(topic, t, payload)

    def raw_logger(self, topic: str):
        """The channel's own ``log(payload, log_time_ns, None)`` of a cdr or json topic, for
        a writer that logs many packed messages itself (``auv.batch.record``); it must call
        ``counted`` for them."""
        self._dirty = True
        return self._log[topic]

    def counted(self, topic: str, n: int) -> None:
        """Count n messages logged through ``raw_logger``."""
        self.counts[topic] = self.counts.get(topic, 0) + n
        self._dirty = True

    def pack_rows(self, topic: str, **cols) -> list[bytes]:
        """The messages of n rows of a cdr topic at once (vectorised; ``cdr.pack_rows``):
        each field a column, (n,) or (n, k); a sensor topic's ``kind`` is implied. For a
        process that buffers rows (the plant's steps of a tick) and for batch runs."""
        tp = TOPICS[topic]
        n = len(cols["t" if "t" in cols else "t_arrival"])
        prefix = cdr.string(topic.rsplit("/", 1)[1]) if topic.startswith("/sensor/") else b""
        return cdr.pack_rows(tp, n, cols, prefix)

    def log_rows(self, topic: str, **cols) -> None:
        """n rows of a cdr topic (``pack_rows``), logged in their order at their times (``t``,
        or ``t_arrival`` for a sensor); viewer topics are not derived from them."""
        t = np.asarray(cols["t" if "t" in cols else "t_arrival"], float).tolist()
        put = self._put
        for ti, payload in zip(t, self.pack_rows(topic, **cols)):
            put(topic, ti, payload)

    def _drop(self, topic: str) -> None:
        self.dropped[topic] = self.dropped.get(topic, 0) + 1

    def log_json(self, topic: str, t: float, obj: dict) -> None:
        """A JSON topic of the table (events, counters, run info): ``obj`` gets ``t``."""
        try:
            payload = json.dumps({"t": t, **obj}, default=_json_default,
                                 allow_nan=True).encode()
        except (TypeError, ValueError):
            self._drop(topic)
            return
        self._put(topic, t, payload)

    # ------------------------------------------------------------------ buffering
    def _hold(self, topic: str, row: tuple) -> None:
        rows = self._rows[topic]
        rows.append(row)
        if len(rows) >= self.buffer_rows or self._pack_due:
            self.pack_buffered()

    def pack_buffered(self) -> None:
        """Pack and log every row held (buffered mode); ``close`` does it too."""
        self._pack_due = False
        for topic, rows in self._rows.items():
            if not rows:
                continue
            self._rows[topic] = []
            names = _BUFFERED[topic]
            try:
                cols = {k: np.array(v, dtype=np.float64) for k, v in zip(names, zip(*rows))}
                payloads = self.pack_rows(topic, **cols)
            except (TypeError, ValueError):           # a bad row: one by one, it is dropped
                keep, self._rows = self._rows, {}
                unbuffered = {"/truth": self.log_truth, "/estimate": self.log_estimate,
                              "/reference": self.log_reference, "/command": self.log_command}[topic]
                for row in rows:
                    unbuffered(*row)
                self._rows = keep
                continue
            put = self._put
            for row, payload in zip(rows, payloads):
                put(topic, row[0], payload)

    # ------------------------------------------------------------------ per plant step / tick
    def log_truth(self, t: float, position, quaternion, euler, nu, thrust, tau, u, b) -> None:
        """``/truth``: the plant's state after a step (arrays as ``PlantState`` has them; u the
        command held over the step). Also the viewer topics of the truth at view rate."""
        if self._rows:
            self._hold("/truth", (t, position, quaternion, euler, nu, thrust, tau, u, b))
        else:
            self._truth_now(t, position, quaternion, euler, nu, thrust, tau, u, b)
        if t >= self._next_view["truth"]:
            self._next_view["truth"] = _next(self._next_view["truth"], t, self._view_dt)
            self.view_truth(t, position, quaternion, thrust)

    def _truth_now(self, t, position, quaternion, euler, nu, thrust, tau, u, b) -> None:
        try:
            thr, uu = cdr.vec(thrust), cdr.vec(u)
            payload = b"".join((cdr.HEADER, cdr.f64(t), cdr.vec(position), cdr.vec(quaternion),
                                cdr.vec(euler), cdr.vec(nu), cdr.count(len(thr) >> 3), thr,
                                cdr.vec(tau), cdr.count(len(uu) >> 3), uu, cdr.vec(b)))
        except (TypeError, ValueError):
            self._drop("/truth")
            return
        if len(payload) != _TRUTH_BYTES + len(thr) + len(uu):
            self._drop("/truth")
            return
        self._put("/truth", t, payload)

    def log_truth_rows(self, t, position, quaternion, euler, nu, thrust, tau, u, b) -> None:
        """``log_truth`` of m plant steps at once: times t (m,), each field an (m, k) column
        and u (n_u,) the command held over all of them (the plant process's steps of one
        tick). The same messages in the same order, viewer topics included; the m rows are
        packed as one float64 array instead of m byte joins (about a quarter of the time).
        Columns of other shapes (or buffered mode) take the per-row path, which drops them."""
        tl = np.asarray(t, float).tolist()
        m = len(tl)
        try:
            if self._rows or np.shape(b) != (m, 6):
                raise ValueError("per row")
            n_t, n_u = np.shape(thrust)[1], np.size(u)
            a = 17 + 1 + n_t                               # t, position .. nu, count, thrust
            M = np.empty((m, a + 6 + 1 + n_u + 6))
            M[:, 0] = tl
            M[:, 1:4] = position
            M[:, 4:8] = quaternion
            M[:, 8:11] = euler
            M[:, 11:17] = nu
            M[:, 18:a] = thrust
            M[:, a:a + 6] = tau
            M[:, a + 7:a + 7 + n_u] = u
            M[:, a + 7 + n_u:] = b
            C = M.view(np.uint64)                          # the two sequences' count slots
            C[:, 17] = n_t
            C[:, a + 6] = n_u
        except (TypeError, ValueError, IndexError):
            cols = (position, quaternion, euler, nu, thrust, tau)
            for j, tj in enumerate(tl):
                self.log_truth(tj, *(np.asarray(c)[j] for c in cols), u, np.asarray(b)[j])
            return
        blob, L = M.tobytes(), 8 * M.shape[1]
        head, log, nxt = cdr.HEADER, self._log["/truth"], self._next_view
        for j, tj in enumerate(tl):
            log(head + blob[j * L:(j + 1) * L], ns(tj), None)
            if tj >= nxt["truth"]:
                nxt["truth"] = _next(nxt["truth"], tj, self._view_dt)
                self.view_truth(tj, M[j, 1:4], M[j, 4:8], M[j, 18:a])
        self.counts["/truth"] = self.counts.get("/truth", 0) + m
        self._dirty = True

    def log_state(self, state, u) -> None:
        """``log_truth`` of a ``PlantState`` and the command it held."""
        self.log_truth(state.t, state.position, state.quaternion, state.euler, state.nu,
                       state.thrust, state.tau, u, state.b)

    def log_battery(self, t: float, voltage: float, current: float, remaining: float) -> None:
        """``/truth/battery``: the pack's true state (per control tick)."""
        try:
            payload = cdr.HEADER + _F4.pack(t, voltage, current, remaining)
        except (TypeError, struct_error):
            self._drop("/truth/battery")
            return
        self._put("/truth/battery", t, payload)

    def log_sample(self, sample, t_arrival: float | None = None) -> None:
        """``/sensor/<kind>``: a sensor sample as released (``t_arrival`` defaults to its
        ``t_avail``; a receiver passes its own arrival stamp). Log time: t_arrival."""
        kind = getattr(sample, "kind", None)
        topic = _SENSOR_TOPIC.get(kind)
        if topic is None:
            self._drop("/sensor/?")
            return
        ta = sample.t_avail if t_arrival is None else t_arrival
        try:
            meas = _MEASURE[kind](sample)
            payload = b"".join((_KIND_PREFIX[kind], _QDD.pack(sample.seq, sample.t_meas, ta),
                                cdr.count(len(meas) >> 3), meas))
        except (TypeError, ValueError, AttributeError, struct_error):
            self._drop(topic)
            return
        self._put(topic, ta, payload)

    def log_samples(self, samples: Iterable) -> None:
        for s in samples:
            self.log_sample(s)

    def log_estimate(self, t: float, eta, nu, fixes_accepted: float = 0,
                     fixes_rejected: float = 0) -> None:
        """``/estimate`` (per control tick), and ``/viz/estimate`` at view rate."""
        if self._rows:
            self._hold("/estimate", (t, eta, nu, fixes_accepted, fixes_rejected))
            self._view_estimate(t, eta)
            return
        try:
            payload = b"".join((cdr.HEADER, cdr.f64(t), cdr.vec(eta), cdr.vec(nu),
                                _DD.pack(fixes_accepted, fixes_rejected)))
        except (TypeError, ValueError, struct_error):
            self._drop("/estimate")
            return
        if len(payload) != 4 + 8 * 15:
            self._drop("/estimate")
            return
        self._put("/estimate", t, payload)
        self._view_estimate(t, eta)

    def _view_estimate(self, t: float, eta) -> None:
        if t >= self._next_view["estimate"]:
            self._next_view["estimate"] = _next(self._next_view["estimate"], t, self._view_dt)
            self.view_pose("/viz/estimate", t, eta)

    def log_reference(self, t: float, ref_eta, eta_d, path_slip: float = math.nan) -> None:
        """``/reference`` (per control tick): the guidance reference and the law's desired
        pose; ``/viz/reference`` at view rate."""
        if self._rows:
            self._hold("/reference", (t, ref_eta, eta_d, path_slip))
            self._view_reference(t, ref_eta)
            return
        try:
            payload = b"".join((cdr.HEADER, cdr.f64(t), cdr.vec(ref_eta), cdr.vec(eta_d),
                                cdr.f64(path_slip)))
        except (TypeError, ValueError, struct_error):
            self._drop("/reference")
            return
        if len(payload) != 4 + 8 * 14:
            self._drop("/reference")
            return
        self._put("/reference", t, payload)
        self._view_reference(t, ref_eta)

    def _view_reference(self, t: float, ref_eta) -> None:
        if t >= self._next_view["reference"]:
            self._next_view["reference"] = _next(self._next_view["reference"], t, self._view_dt)
            self.view_pose("/viz/reference", t, ref_eta)

    def log_command(self, t: float, tau_cmd, u_cmd, tau_obs, H_s: float,
                    theta_hat=()) -> None:
        """``/command`` (per control tick)."""
        if self._rows:
            self._hold("/command", (t, tau_cmd, u_cmd, tau_obs, H_s, theta_hat))
            return
        try:
            uu, th = cdr.vec(u_cmd), cdr.vec(theta_hat)
            payload = b"".join((cdr.HEADER, cdr.f64(t), cdr.vec(tau_cmd), cdr.count(len(uu) >> 3),
                                uu, cdr.vec(tau_obs), cdr.f64(H_s), cdr.count(len(th) >> 3), th))
        except (TypeError, ValueError, struct_error):
            self._drop("/command")
            return
        if len(payload) != _COMMAND_BYTES + len(uu) + len(th):
            self._drop("/command")
            return
        self._put("/command", t, payload)

    def log_loop(self, t: float, tick: int, compute_s: float, lateness_s: float,
                 overruns: int, skipped_deadlines: int) -> None:
        """``/loop`` (per control tick of the autopilot process)."""
        try:
            payload = cdr.HEADER + _F6.pack(t, tick, compute_s, lateness_s, overruns,
                                            skipped_deadlines)
        except (TypeError, struct_error):
            self._drop("/loop")
            return
        self._put("/loop", t, payload)

    def autopilot_sink(self, deferred: bool = False) -> "AutopilotSink":
        """A ``LogSink`` for ``autopilot.core.Autopilot``: its row each tick becomes
        ``/estimate`` (with an observer), ``/reference`` and ``/command``. ``deferred``: the
        rows are only held (by reference) until ``sink.write()``, so that a process writes
        them after its command is out, off the lockstep's critical path."""
        return AutopilotSink(self, deferred)

    # ------------------------------------------------------------------ events, rare
    def log_info(self, t: float, info: dict) -> None:
        """``/run/info``: what the run is (a JSON object)."""
        self.log_json("/run/info", t, info)

    def log_counters(self, t: float, counters: dict) -> None:
        """``/observer/counters``: cumulative counters (at most 1 Hz, and at the end)."""
        self.log_json("/observer/counters", t, {"counters": counters})

    def log_plant_event(self, t: float, kind: str, what: str = "", at: float | None = None) -> None:
        """``/events/plant`` and ``/log``: a plant event as applied (``plant_sim.events``
        Transition: t, at, kind, what), or the plant's divergence (kind "diverged")."""
        self.log_json("/events/plant", t, {"at": t if at is None else at, "kind": kind, "what": what})
        self.log_text(t, f"plant {kind}: {what}", level="WARNING")

    def log_mode(self, t: float, mode: str, armed: bool | None = None,
                 failsafe: str | None = None, reason: str = "") -> None:
        """``/events/mode`` and ``/log``: a mode change or a failsafe."""
        self.log_json("/events/mode", t, {"mode": mode, "armed": armed, "failsafe": failsafe,
                                          "reason": reason})
        text = f"mode {mode}" + (f" armed={armed}" if armed is not None else "") + \
            (f" failsafe {failsafe}" if failsafe else "") + (f": {reason}" if reason else "")
        self.log_text(t, text, level="ERROR" if failsafe else "INFO")

    def log_mavlink(self, t: float, name: str, fields: dict, sysid: int = 0) -> None:
        """``/mavlink/ground``: one MAVLink message the ground station saw."""
        self.log_json("/mavlink/ground", t, {"name": name, "sysid": sysid, "fields": fields})

    def log_text(self, t: float, message: str, level: str = "INFO") -> None:
        """``/log`` (foxglove.Log): a line for the Log panel."""
        ch = self._fox.get("/log")
        if ch is None:
            return
        ch.log(view.log_message(t, message, level, self.name), log_time=ns(t))
        self.counts["/log"] = self.counts.get("/log", 0) + 1
        self._dirty = True

    def log_mission(self, t: float, waypoints_ned) -> None:
        """``/viz/mission``: the mission's waypoints (m NED, (n, 3)) as a GeoJSON line."""
        ch = self._fox.get("/viz/mission")
        if ch is None:
            return
        ch.log(view.mission_geojson(np.asarray(waypoints_ned, float).reshape(-1, 3), self.origin),
               log_time=ns(t))
        self.counts["/viz/mission"] = self.counts.get("/viz/mission", 0) + 1

    # ------------------------------------------------------------------ viewer topics
    def view_truth(self, t: float, position, quaternion, thrust) -> None:
        """The viewer topics of the true state (/tf, /viz/pose, /viz/scene, /viz/fix) now,
        whatever the view rate (``log_truth`` calls it at the view rate)."""
        lt = ns(t)
        out = self._pb
        for topic, payload in self.view_truth_bytes(t, position, quaternion, thrust):
            out[topic](payload, lt, None)

    def view_truth_bytes(self, t: float, position, quaternion, thrust) -> list[tuple[str, bytes]]:
        """(topic, protobuf bytes) of ``view_truth``'s messages, in their order (none without
        the viewer topics); for a writer that logs them itself (``auv.batch.record``)."""
        if "/viz/pose" not in self._pb:
            return []
        stamp = view.timestamp(t)
        pose = view.pose(position, quaternion)
        out = [("/tf", view.transforms(stamp, pose)), ("/viz/pose", view.pose_in_frame(stamp, pose))]
        if self._scene is not None:
            out.append(("/viz/scene", self._scene.update(stamp, thrust)))
        if self._geo is not None:
            out.append(("/viz/fix", view.location_fix(stamp, self._geo, position)))
        return out

    def view_truth_rows(self, t, position, quaternion, thrust) -> list[tuple[str, list[bytes]]]:
        """``view_truth_bytes`` of many rows at once (times t (n,), positions (n, 3),
        quaternions (n, 4), thrusts (n, m)): (topic, the messages of its n rows), in
        ``view_truth``'s topic order, bit for bit."""
        if "/viz/pose" not in self._pb:
            return []
        t = np.asarray(t, float)
        V = view.pose_values(position, quaternion)
        out = [("/tf", view.transforms_rows(t, V)), ("/viz/pose", view.poses_in_frame(t, V))]
        if self._scene is not None:
            out.append(("/viz/scene", self._scene.updates(t, thrust)))
        if self._geo is not None:
            out.append(("/viz/fix", view.location_fixes(t, self._geo, position)))
        return out

    def view_pose(self, topic: str, t: float, eta) -> None:
        """A PoseInFrame (``/viz/estimate``, ``/viz/reference``) of a pose eta (m, rad) now."""
        payload = self.view_pose_bytes(topic, t, eta)
        if payload is not None:
            self._pb[topic](payload, ns(t), None)

    def view_pose_bytes(self, topic: str, t: float, eta) -> bytes | None:
        """``view_pose``'s message (None: no such viewer topic, or eta not 6 finite values)."""
        if topic not in self._pb:
            return None
        try:
            e = np.asarray(eta, float).tolist()
        except (TypeError, ValueError):
            return None
        if len(e) != 6 or not math.isfinite(sum(e)):
            return None
        return view.pose_in_frame(view.timestamp(t), view.pose_euler(e))

    def view_logger(self, topic: str):
        """The raw ``log(payload, log_time_ns, None)`` of a viewer topic (None: not written)."""
        return self._pb.get(topic)

    # ------------------------------------------------------------------ flushing, closing
    def _flush_loop(self, period: float, age: float) -> None:
        """Every ``period`` s of wall time: the writer flushed (if anything came); with
        buffering, every ``age`` s the loop is told to pack its rows at its next call."""
        step = age if age > 0 else period
        waited = 0.0
        while not self._stop.wait(step):
            if age > 0:
                self._pack_due = True
            waited += step
            if waited >= period - 1e-9:
                waited = 0.0
                if self._dirty and self.writer is not None:
                    self.flush()

    def flush(self) -> None:
        """Write the chunk in progress to disk (the thread does this every flush period)."""
        with self._lock:
            if self.writer is not None and not self._closed:
                self._dirty = False
                self.writer.flush()

    def close(self, end: dict | None = None, t: float | None = None) -> None:
        """Write ``/run/end`` when ``end`` is given (a JSON object: wall_time_s,
        diverged_at_s, controller_faults, last_fault, counters, ...) at sim time ``t`` (the
        run's last time; 0 if not given), then the MCAP summary and footer; stop the
        flusher, close the channels. Idempotent."""
        if self._closed:
            return
        if self._rows:
            self.pack_buffered()
        if end is not None:
            self.log_json("/run/end", 0.0 if t is None else t, end)
        self._stop.set()
        if self._flusher is not None:
            self._flusher.join()
        with self._lock:
            self._closed = True
            if self.writer is not None:
                self.writer.close()
        for ch in (*self._ch.values(), *self._fox.values()):
            ch.close()

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class AutopilotSink:
    """The autopilot's per-tick log row (``autopilot.core.row_keys``) into a Recorder."""

    def __init__(self, rec: Recorder, deferred: bool = False) -> None:
        self.rec = rec
        self.deferred = deferred
        self._held: list[tuple[tuple, tuple]] = []
        self._idx: dict[tuple, tuple] = {}

    def append(self, **row: Any) -> None:
        self.append_row(tuple(row), tuple(row.values()))

    def append_row(self, keys: tuple[str, ...], values: tuple) -> None:
        if self.deferred:
            self._held.append((keys, values))
        else:
            self._write(keys, values)

    def write(self) -> None:
        """Write the rows held (deferred mode), in their order; ``close`` of the process
        calls it too."""
        held, self._held = self._held, []
        for keys, values in held:
            self._write(keys, values)

    def _write(self, keys: tuple[str, ...], values: tuple) -> None:
        ix = self._idx.get(keys)
        if ix is None:
            pos = {k: i for i, k in enumerate(keys)}
            ix = self._idx[keys] = tuple(pos.get(k) for k in _ROW)
        (i_ee, i_en, i_fa, i_fr, i_t, i_ed, i_re, i_tc, i_uc, i_to, i_h, i_th, i_ps) = ix
        v = values
        t = v[i_t]
        rec = self.rec
        if i_ee is not None:
            rec.log_estimate(t, v[i_ee], v[i_en], v[i_fa], v[i_fr])
        rec.log_reference(t, v[i_re], v[i_ed], math.nan if i_ps is None else v[i_ps])
        rec.log_command(t, v[i_tc], v[i_uc], v[i_to], v[i_h], () if i_th is None else v[i_th])


_ROW = ("est_eta", "est_nu", "fixes_accepted", "fixes_rejected", "t", "eta_d", "ref_eta",
        "tau_cmd", "u_cmd", "tau_obs", "H_s", "theta_hat", "path_slip")

struct_error = struct.error
_BUFFERED = {tp: tuple(f.name for f in TOPICS[tp].fields)
             for tp in ("/truth", "/estimate", "/reference", "/command")}
_TRUTH_BYTES = 4 + 8 * (1 + 3 + 4 + 3 + 6 + 1 + 6 + 1 + 6)     # without the two sequences
_COMMAND_BYTES = 4 + 8 * (1 + 6 + 1 + 6 + 1 + 1)
_D1 = struct.Struct("<d")
_DD = struct.Struct("<dd")
_F4 = struct.Struct("<dddd")
_F6 = struct.Struct("<dddddd")
_QDD = struct.Struct("<Qdd")
_SENSOR_TOPIC = {k: sensor_topic(k) for k in SENSOR_MEASUREMENT}
_KIND_PREFIX = {k: cdr.HEADER + cdr.string(k) for k in SENSOR_MEASUREMENT}


_V = cdr.vec
_MEASURE = {            # the measurement bytes of each kind, in SENSOR_MEASUREMENT order
    "ins": lambda s: b"".join((_V(s.euler), _V(s.omega), _V(s.velocity), _V(s.position_dr))),
    "depth": lambda s: _D1.pack(s.depth),
    "beacon": lambda s: _V(s.position) + _D1.pack(s.sigma),
    "gnss": lambda s: _V(s.position) + _D1.pack(s.sigma),
    "power": lambda s: _F4.pack(s.voltage, s.current, s.consumed_ah, s.remaining),
}


def _raw_log(ch):
    """A channel's raw ``log(payload, log_time_ns, sink)``, skipping the Python wrapper's
    checks when the SDK exposes it."""
    base = getattr(ch, "base", None)
    return base.log if base is not None else (lambda b, t, _s: ch.log(b, log_time=t))


def measurement_bytes(sample) -> bytes:
    """The float64 bytes of a sensor sample's measurement, in SENSOR_MEASUREMENT order."""
    return _MEASURE[sample.kind](sample)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON: {type(o).__name__}")
