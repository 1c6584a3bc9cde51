"""The live Foxglove view of the autopilot process: a Foxglove WebSocket on loopback.

``auv hil --foxglove [PORT]`` / ``auv run --foxglove [PORT]`` start it in the autopilot
process (``autopilot --foxglove PORT``). Foxglove (app or web) connects to
``ws://127.0.0.1:PORT`` and, with ``configs/foxglove/auv.json``, shows:

- 3D: the vehicle as a model-free scene (``/viz/scene``, ``foxglove.SceneUpdate``): the hull
  as a capsule (cylinder + 2 spheres, the vehicle file's ``hull``: 1.5 m x 0.2 m for MARES) in
  ``base_link`` at the true pose, one arrow per thruster (its actual force, 1 m at f_max, blue
  forward, red reverse); ``/viz/tracks``: lines of the true track, the estimate's, the
  reference's and the mission path; the poses (``foxglove.PoseInFrame``): ``/viz/pose``
  (truth), ``/viz/estimate``, ``/viz/reference``.
- Map: the truth (``/viz/fix``) and the estimate (``/viz/fix_estimate``) as
  ``foxglove.LocationFix`` about the NED origin, the mission path (``/viz/mission``,
  ``foxglove.GeoJSON``: the scenario's reference path, replaced by an uploaded MAVLink mission).
- Plot: ``/viz/errors`` (JSON): tracking error |p_hat - p_ref|, estimate error |p_hat - p|,
  depth estimate and truth.
- Log (``/log``, ``foxglove.Log``): mode changes, arming, failsafes and the safe state.

The topic names, frames and drawing are those of ``auv.record.topics`` (a run's MCAP files),
so one layout opens both; ``LIVE_ONLY`` are the live view's own. Frames: ``world`` is z-up
(what the 3D panel expects); ``ned`` is ``world`` rotated by pi about x; ``base_link`` the
body frame (x forward, y starboard, z down) at the true pose (at the estimate on CAN, which
carries no truth).

Times are simulation time: every message's log time and stamp is the control time in ns,
and the server broadcasts it as its clock (``Capability.Time``), so a lockstep run that goes
30x faster than the wall clock is shown on its own time axis.

Cost (``benchmarks/bench_live.py``): the view is published every ``every`` control ticks
(``rate_hz``: 10 Hz of simulation time by default, ``--foxglove-rate``); within a publish the
scene goes at 5 Hz, the Map's fixes at 2 Hz, the tracks at 1 Hz; only the topics a client
subscribes to are built, and nothing but the tracks while nobody is subscribed. The poses and
transforms and the scene are the recorder's hand-packed protobuf (``auv.record.pb`` via
``auv.record.view``) on raw channels with the SDK's own schemas. The truth
comes from the plant's ``truth`` topic (zenoh only: truth is never put on CAN), at the
plant's ``--truth-every`` (10 Hz by default). Latitude / longitude come from a quadratic
fitted once to ``auv.vehicle.geo`` (pymap3d), ``GeoMap``: a call of the exact map costs ~2 ms.

The server has its own ``foxglove.Context``, not the autopilot's ``Recorder``'s: in this
process the truth arrives from the bus, and its views (/tf, /viz/pose, /viz/scene, /viz/fix)
belong to the plant's MCAP, not the autopilot's (a Context's MCAP sink takes every channel).

Nothing here raises into the loop: an error is counted (``stats()``) and reported once.
"""
from __future__ import annotations

import json
import math
import sys
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from auv.loopback import is_loopback_host
from auv.vehicle.geo import ned_to_geodetic
from auv.vehicle.mission import Origin

from . import pb, view
from .recorder import VehicleGeometry
from .view import quat_of_euler
from .topics import FRAME_NED, TOPICS, VIEW_RATE

DEFAULT_PORT = 8765
TRACK_SEGMENT = 50            # points per track line entity (a new entity after that)
FIX_EVERY = 5                 # the Map's fixes every 5th publish (2 Hz)
SCENE_EVERY = 2               # the hull and thrust arrows every 2nd (5 Hz; the hull follows /tf)
TRACK_EVERY = 10              # the tracks go out every 10th publish (1 Hz), the vehicle at 10 Hz
TRACK_COLOURS = {"track": (0.2, 0.9, 0.3), "estimate_track": (0.95, 0.75, 0.1),
                 "reference_track": (0.9, 0.2, 0.9), "mission": (0.3, 0.6, 1.0)}


@dataclass(frozen=True)
class LiveTopic:
    topic: str
    schema: str               # Foxglove schema name (protobuf), or ours (json)
    encoding: str
    holds: str


def _table(name: str) -> LiveTopic:
    tp = TOPICS[name]
    return LiveTopic(tp.name, tp.schema, tp.encoding, tp.holds)


# the viewer topics of auv.record.topics (so one layout opens a run's MCAP and the live view),
# then the live view's own: the estimate on the Map and the errors for the Plot panel
LIVE_TOPICS: tuple[LiveTopic, ...] = (
    *(_table(n) for n in ("/tf", "/viz/pose", "/viz/estimate", "/viz/reference", "/viz/scene",
                          "/viz/fix", "/viz/mission", "/log")),
    LiveTopic("/viz/tracks", "foxglove.SceneUpdate", "protobuf",
              "lines in ned: the true track, the estimate's, the reference's, the mission path"),
    LiveTopic("/viz/fix_estimate", "foxglove.LocationFix", "protobuf",
              "the estimated position as latitude / longitude / altitude (Map panel)"),
    LiveTopic("/viz/errors", "auv/LiveErrors", "json",
              "{t, tracking_error_m: |p_hat - p_ref|, estimate_error_m: |p_hat - p|, "
              "depth_estimate_m, depth_truth_m} (Plot panel)"),
)
LIVE_ONLY = ("/viz/tracks", "/viz/fix_estimate", "/viz/errors")

ERRORS_SCHEMA = {
    "type": "object", "title": "auv/LiveErrors",
    "properties": {k: {"type": "number"} for k in
                   ("t", "tracking_error_m", "estimate_error_m", "depth_estimate_m",
                    "depth_truth_m")},
}



class LiveViewError(ValueError):
    """The live view cannot be served as asked (a host off this machine, a port taken)."""


def check_loopback(host: str) -> str:
    """``host`` if it is a loopback address (127.0.0.0/8, ::1, localhost), else ValueError:
    the live view is never served off this machine."""
    if not is_loopback_host(host):
        raise LiveViewError(f"--foxglove-host {host}: not a loopback address (the live view "
                            "is served on 127.0.0.1 only)")
    return host


def check_port(port: int) -> int:
    if not 1 <= int(port) <= 65535:
        raise LiveViewError(f"--foxglove {port}: a port is 1..65535")
    return int(port)


def check_rate(rate: float) -> float:
    if not 0.1 <= float(rate) <= 100.0:
        raise LiveViewError(f"--foxglove-rate {rate:g}: expected 0.1..100 Hz")
    return float(rate)


class GeoMap:
    """NED (n, e) -> (lat, lon) about the origin as a quadratic in (n, e), fitted once (least
    squares) to the exact map (``auv.vehicle.geo.ned_to_geodetic``, pymap3d) on a 9 x 9 grid
    over +-``span`` m: a call of the exact map costs ~2 ms here, this one ~1 us; the third-
    order rest is ~d^3 / R^2 (< 1 mm within 2 km, tested)."""

    def __init__(self, origin: Origin, span: float = 2000.0) -> None:
        g = np.linspace(-span, span, 9)
        n, e = (a.ravel() for a in np.meshgrid(g, g))
        lat, lon, _ = ned_to_geodetic(n, e, np.zeros_like(n), origin)
        A = np.column_stack([np.ones_like(n), n, e, n * n, n * e, e * e])
        self.c_lat = np.linalg.lstsq(A, np.asarray(lat) - origin.lat, rcond=None)[0].tolist()
        self.c_lon = np.linalg.lstsq(A, np.asarray(lon) - origin.lon, rcond=None)[0].tolist()
        self.lat0, self.lon0 = origin.lat, origin.lon

    def __call__(self, n: float, e: float) -> tuple[float, float]:
        a, b = self.c_lat, self.c_lon
        nn, ne, ee = n * n, n * e, e * e
        return (self.lat0 + a[0] + a[1] * n + a[2] * e + a[3] * nn + a[4] * ne + a[5] * ee,
                self.lon0 + b[0] + b[1] * n + b[2] * e + b[3] * nn + b[4] * ne + b[5] * ee)


def _raw_channel(topic: str, context):
    """A raw protobuf channel with the SDK's schema of a viewer topic (``view.SCHEMAS``):
    the recorder's hand-packed bytes (``auv.record.pb``) are logged on it."""
    from foxglove import Channel
    return Channel(topic, schema=view.SCHEMAS[topic], message_encoding="protobuf",
                   context=context)


def pose_in_frame(ns: int, p, q) -> bytes:
    """foxglove.PoseInFrame in ned at ns of a NED position and a scalar-first quaternion."""
    return view.pose_in_frame(pb.timestamp_ns(ns), view.pose(p, q))


def frame_transforms(ns: int, p, q) -> bytes:
    """foxglove.FrameTransforms at ns: world -> ned and ned -> base_link at (p, q)."""
    return view.transforms(pb.timestamp_ns(ns), view.pose(p, q))


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


class Build:
    """The Foxglove messages of the view, from NED positions and body -> NED quaternions
    (scalar first), as ``auv.record.topics`` describes them (frames, capsule, arrows)."""

    def __init__(self, vehicle: VehicleGeometry) -> None:
        from foxglove import messages as fm
        self.fm = fm
        self.vehicle = vehicle
        self.levels = {"DEBUG": fm.LogLevel.Debug, "INFO": fm.LogLevel.Info,
                       "WARNING": fm.LogLevel.Warning, "ERROR": fm.LogLevel.Error}

    def stamp(self, t: float):
        ns = _ns(t)
        return self.fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)

    def pose(self, p, q):
        fm = self.fm
        return fm.Pose(position=fm.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                       orientation=fm.Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]),
                                                 w=float(q[0])))

    def mission_geojson(self, ned: np.ndarray, geo: "GeoMap"):
        """Waypoints (m NED) as a GeoJSON line and points (lon, lat order)."""
        coords = [list(geo(float(n), float(e)))[::-1] for n, e, _ in ned]
        feats = [{"type": "Feature", "properties": {"name": "mission"},
                  "geometry": {"type": "LineString", "coordinates": coords}}]
        return self.fm.GeoJson(geojson=json.dumps({"type": "FeatureCollection",
                                                   "features": feats}))

    def log(self, t: float, message: str, level: str, name: str):
        return self.fm.Log(timestamp=self.stamp(t), level=self.levels.get(level, self.levels["INFO"]),
                           message=message, name=name, file="", line=0)


class LiveView:
    """The Foxglove WebSocket server and its messages. ``tick`` is called once per control
    tick (cheap: it returns at once on the ticks it does not publish); ``truth`` with each
    plant truth state from the bus; ``event`` for a line of the log."""

    def __init__(self, port: int, origin: Origin, period: float, vehicle: VehicleGeometry,
                 host: str = "127.0.0.1",
                 rate_hz: float = VIEW_RATE, mission_ned: np.ndarray | None = None,
                 context=None, name: str = "auv autopilot") -> None:
        import foxglove
        from foxglove import Channel, Context
        from foxglove import channels as ch
        from foxglove import messages as fm
        from foxglove.websocket import Capability
        check_loopback(host)
        if port != 0:                               # 0: any free port (benchmarks)
            check_port(port)
        self.fm = fm
        self.b = Build(vehicle)
        self.origin = origin
        self.ctx = context if context is not None else Context()
        self.geo = GeoMap(origin)
        self.period = float(period)
        self.every = max(1, int(round(1.0 / (rate_hz * self.period))))
        self.vehicle = vehicle
        c = self.ctx
        self.ch_tf = _raw_channel("/tf", c)
        self.ch_pose = _raw_channel("/viz/pose", c)
        self.ch_est = _raw_channel("/viz/estimate", c)
        self.ch_ref = _raw_channel("/viz/reference", c)
        self.ch_scene = _raw_channel("/viz/scene", c)
        self.scene = view.Scene(vehicle)
        self.ch_tracks = ch.SceneUpdateChannel("/viz/tracks", context=c)
        self.ch_fix = ch.LocationFixChannel("/viz/fix", context=c)
        self.ch_fix_est = ch.LocationFixChannel("/viz/fix_estimate", context=c)
        self.ch_mission = ch.GeoJsonChannel("/viz/mission", context=c)
        self.ch_log = ch.LogChannel("/log", context=c)
        self.ch_err = Channel("/viz/errors", message_encoding="json", schema=ERRORS_SCHEMA,
                              context=c)
        self._resend = True                        # a client subscribed: send the whole scene
        self._subs = 0                             # subscriptions open (the server's thread)
        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=port, context=c, capabilities=[Capability.Time],
                server_listener=_Listener(self))
        except Exception as exc:                  # the port taken, most likely
            raise LiveViewError(f"--foxglove {port}: cannot serve on {host}:{port} "
                                f"({type(exc).__name__}: {exc})") from None
        self.port = self.server.port
        self.k = 0
        self.n_published = 0
        self.n_errors = 0
        self.cost_s = 0.0                          # s of perf_counter spent in tick()
        self.cpu_s = 0.0                           # s of this thread's CPU time in tick()
        self.cost_max_s = 0.0
        self.n_calls = 0
        self._tracks: dict[str, list[list]] = {"track": [[]], "estimate_track": [[]],
                                               "reference_track": [[]]}
        self._est_hist: deque = deque(maxlen=64)   # (t, p_hat): the estimate at a truth's time
        self._truth_pending = None
        self._truth_seen = False
        self._mission_ned = None if mission_ned is None else np.asarray(mission_ned, float)
        self._mission_key: object = None
        self._mission_sent_t = -math.inf
        self._state: dict = {}
        self.hello: str | None = None              # a log line at the first tick

    # ---- the loop's calls ----------------------------------------------------------------
    def tick(self, t: float, eta_hat, ref_eta, thrust, safe: bool = False,
             commands=None) -> None:
        """One control tick: the estimate eta_hat (6), the reference pose (or None), the
        thrust command (N), the loop's safe state, and the MAVLink side's ``VehicleCommands``
        (mode, armed, failsafes, mission) when there is one."""
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            if self.hello is not None:
                self.event(t, self.hello)
                self.hello = None
            self._events(t, safe, commands)
            k, self.k = self.k, self.k + 1
            if k % self.every == 0 and eta_hat is not None:
                self._publish(t, np.asarray(eta_hat, dtype=float),
                              None if ref_eta is None else np.asarray(ref_eta, dtype=float),
                              np.asarray(thrust, dtype=float), commands)
        except Exception as exc:                  # the view must never stop the loop
            self._error(exc)
        self._cost(t0, c0)

    def tick_autopilot(self, t: float, ap, thrust, safe: bool, bridge=None) -> None:
        """``tick`` from the autopilot process's objects: the ``Autopilot`` (its estimate and
        reference) and the MAVLink bridge (its commands; the reference only while driving)."""
        est = ap.estimate
        ref = ap.reference[0] if bridge is None or bridge.driving else None
        self.tick(t, None if est is None else est.eta, None if ref is None else ref.eta,
                  thrust, safe, None if bridge is None else bridge.mav.commands)

    def truth(self, state) -> None:
        """A plant truth state (``PlantState``) from the bus; shown with the next publish."""
        self._truth_pending = state

    def event(self, t: float, text: str, level: str = "INFO") -> None:
        try:
            self.ch_log.log(self.b.log(t, text, level, "autopilot"), log_time=_ns(t))
        except Exception as exc:
            self._error(exc)

    def stats(self) -> dict:
        return {"port": self.port, "every_ticks": self.every, "published": self.n_published,
                "errors": self.n_errors, "calls": self.n_calls, "truth_seen": self._truth_seen,
                "mean_us_per_tick": 1e6 * self.cost_s / self.n_calls if self.n_calls else math.nan,
                "cpu_us_per_tick": 1e6 * self.cpu_s / self.n_calls if self.n_calls else math.nan,
                "max_us": 1e6 * self.cost_max_s}

    def close(self) -> None:
        try:
            self.server.stop()
        except Exception as exc:
            self._error(exc)

    # ---- building ------------------------------------------------------------------------
    def _publish(self, t: float, eta: np.ndarray, ref: np.ndarray | None, thrust: np.ndarray,
                 commands) -> None:
        if self._subs <= 0:                       # nobody watching: keep the tracks only
            truth, self._truth_pending = self._truth_pending, None
            self._truth_seen = self._truth_seen or truth is not None
            self._tracks_update(t, _ns(t), eta, ref, truth, commands)
            self.n_published += 1
            return
        ns = _ns(t)
        self.server.broadcast_time(ns)
        q_hat = quat_of_euler(*eta[3:6].tolist())
        p_hat = eta[:3].tolist()
        truth, self._truth_pending = self._truth_pending, None
        self._est_hist.append((t, p_hat))
        # the body frame is the truth's (as the plant's MCAP has it); with no truth on the
        # bus (CAN) the estimate's, said once in the log
        body = None
        if truth is not None:
            self._truth_seen = True
            body = (truth.t, truth.position.tolist(), truth.quaternion.tolist(), truth.thrust)
        elif not self._truth_seen and self.n_published >= 20:
            if self.n_published == 20:
                self.event(t, "no truth on this bus: the vehicle is drawn at the estimate",
                           "WARNING")
            body = (t, p_hat, q_hat, thrust)
        if body is not None:
            tb, p_b, q_b, f_b = body
            nb = _ns(tb)
            if self.ch_tf.has_sinks():
                self.ch_tf.log(frame_transforms(nb, p_b, q_b), log_time=nb)
            if self.ch_pose.has_sinks() and truth is not None:
                self.ch_pose.log(pose_in_frame(nb, p_b, q_b), log_time=nb)
            if self.ch_scene.has_sinks() and self.n_published % SCENE_EVERY == 0:
                self.ch_scene.log(self.scene.update(pb.timestamp_ns(nb), f_b), log_time=nb)
            if truth is not None and self.ch_fix.has_sinks() and self.n_published % FIX_EVERY == 0:
                self.ch_fix.log(self._fix(self.b.stamp(tb), p_b), log_time=nb)
        if self.ch_est.has_sinks():
            self.ch_est.log(pose_in_frame(ns, p_hat, q_hat), log_time=ns)
        if ref is not None and self.ch_ref.has_sinks():
            r = ref.tolist()
            self.ch_ref.log(pose_in_frame(ns, r[:3], quat_of_euler(*r[3:6])), log_time=ns)
        if self.ch_fix_est.has_sinks() and self.n_published % FIX_EVERY == 0:
            self.ch_fix_est.log(self._fix(self.b.stamp(t), p_hat), log_time=ns)
        self._errors(t, ns, eta, ref, truth)
        self._tracks_update(t, ns, eta, ref, truth, commands)
        self.n_published += 1

    def _fix(self, stamp, p):
        """LocationFix of a NED position (the fitted map, GeoMap); altitude = -depth."""
        lat, lon = self.geo(float(p[0]), float(p[1]))
        return self.fm.LocationFix(timestamp=stamp, frame_id=FRAME_NED, latitude=lat,
                                   longitude=lon, altitude=self.origin.alt - float(p[2]))

    def _errors(self, t: float, ns: int, eta, ref, truth) -> None:
        if not self.ch_err.has_sinks():
            return
        p = eta[:3].tolist()
        row = f'{{"t":{t!r},"depth_estimate_m":{p[2]!r}'
        if ref is not None:
            row += f',"tracking_error_m":{math.dist(p, ref[:3].tolist())!r}'
        if truth is not None:
            pt = truth.position.tolist()
            row += (f',"estimate_error_m":{math.dist(self._estimate_at(truth.t), pt)!r}'
                    f',"depth_truth_m":{pt[2]!r}')
        self.ch_err.log(row + "}", log_time=ns)

    def _estimate_at(self, t: float) -> np.ndarray:
        """The published estimate nearest in time to t (newest first: truth lags a little)."""
        best, p_best = math.inf, None
        for tk, pk in reversed(self._est_hist):
            dt = abs(tk - t)
            if dt > best:
                break
            best, p_best = dt, pk
        return p_best

    def _mission(self, commands) -> np.ndarray | None:
        """The mission path (NED, m): the uploaded MAVLink mission when there is one, else
        the scenario's reference path given at the start."""
        if commands is not None and commands.mission_version != self._mission_key:
            from auv.vehicle.geo import geodetic_to_ned
            self._mission_key = commands.mission_version
            pts = [(it.lat, it.lon, it.alt) for it in commands.mission
                   if math.isfinite(it.lat) and math.isfinite(it.lon)
                   and (it.lat, it.lon) != (0.0, 0.0)]
            if pts:
                self._mission_ned = geodetic_to_ned(*np.array(pts, dtype=float).T, self.origin)
                self._mission_sent_t = -math.inf
        return self._mission_ned

    def _tracks_update(self, t: float, ns: int, eta, ref, truth, commands) -> None:
        """``/viz/tracks``: each track is line entities of TRACK_SEGMENT points; every
        TRACK_EVERY publishes the segment in progress goes out (all of them after a new
        subscription), and the mission line every 5 s (``/viz/mission`` too)."""
        fm = self.fm
        self._append("estimate_track", eta[:3])
        if ref is not None:
            self._append("reference_track", ref[:3])
        if truth is not None:
            self._append("track", truth.position)
        resend, self._resend = self._resend, False
        mission = self._mission(commands)
        send_mission = mission is not None and (resend or t - self._mission_sent_t > 5.0)
        if send_mission:
            self._mission_sent_t = t
            if self.ch_mission.has_sinks():
                self.ch_mission.log(self.b.mission_geojson(mission, self.geo), log_time=ns)
        if not self.ch_tracks.has_sinks() or not (resend or send_mission
                                                  or self.n_published % TRACK_EVERY == 0):
            return
        stamp = self.b.stamp(t)
        ents = []
        for name, segs in self._tracks.items():
            for j in range(0 if resend else len(segs) - 1, len(segs)):
                if len(segs[j]) >= 2:
                    ents.append(self._line(stamp, f"{name}/{j}", segs[j], TRACK_COLOURS[name]))
        if send_mission:
            ents.append(self._line(stamp, "mission", mission.tolist(),
                                   TRACK_COLOURS["mission"]))
        self.ch_tracks.log(fm.SceneUpdate(entities=ents), log_time=ns)

    def _append(self, name: str, p) -> None:
        segs = self._tracks[name]
        pt = (float(p[0]), float(p[1]), float(p[2]))
        if len(segs[-1]) >= TRACK_SEGMENT:
            segs.append([segs[-1][-1]])              # the next segment starts where it ended
        segs[-1].append(pt)

    def _line(self, stamp, eid: str, pts: list, rgb) -> object:
        fm = self.fm
        return fm.SceneEntity(
            timestamp=stamp, frame_id=FRAME_NED, id=eid,
            lines=[fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip,
                                    pose=self.b.pose((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)),
                                    thickness=2.0, scale_invariant=True,
                                    points=[fm.Point3(x=x, y=y, z=z) for x, y, z in pts],
                                    color=fm.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=1.0))])

    # ---- the log -------------------------------------------------------------------------
    def _events(self, t: float, safe: bool, commands) -> None:
        """Log lines on changes of the safe state, the mode, arming and the failsafes."""
        st = self._state
        if st.get("safe", False) != safe:
            st["safe"] = safe
            self.event(t, "SAFE: sensor loss, zero thrust" if safe else "sensors back: "
                       "leaving the safe state", "WARNING" if safe else "INFO")
        if commands is None:
            return
        mode = commands.mode_name
        if st.get("mode") != mode:
            st["mode"] = mode
            self.event(t, f"mode {mode}")
        if st.get("armed") != commands.armed:
            st["armed"] = commands.armed
            self.event(t, "armed" if commands.armed else "disarmed")
        fs = dict(commands.failsafes)
        old = st.get("failsafes", {})
        if fs != old:
            for k in sorted(fs.keys() - old.keys()):
                self.event(t, f"failsafe {k}: action {fs[k]}", "ERROR")
            for k in sorted(old.keys() - fs.keys()):
                self.event(t, f"failsafe {k} cleared", "WARNING")
            st["failsafes"] = fs

    def _cost(self, t0: float, c0: float) -> None:
        dt = time.perf_counter() - t0
        self.cpu_s += time.thread_time() - c0
        self.cost_s += dt
        self.n_calls += 1
        if dt > self.cost_max_s:
            self.cost_max_s = dt

    def _error(self, exc: Exception) -> None:
        self.n_errors += 1
        if self.n_errors == 1:
            print(f"[autopilot live] error (counted): {type(exc).__name__}: {exc}",
                  file=sys.stderr, flush=True)


class _Listener:
    """Server callbacks (on the server's thread): a new subscription to the scene or the
    mission makes the next publish send everything (the tracks so far, the mission)."""

    def __init__(self, view: LiveView) -> None:
        self.view = view

    def on_subscribe(self, client, channel) -> None:
        self.view._subs += 1
        if channel.topic in ("/viz/tracks", "/viz/mission"):
            self.view._resend = True

    def on_unsubscribe(self, client, channel) -> None:
        self.view._subs -= 1


def sample_path(trajectory: Callable[[float], object] | None, duration: float,
                step: float = 1.0) -> np.ndarray | None:
    """The reference path's positions every ``step`` s (for the mission line), or None."""
    if trajectory is None:
        return None
    ts = np.arange(0.0, duration + 1e-9, step)
    return np.array([np.asarray(trajectory(float(t)).eta, dtype=float)[:3] for t in ts])


def topics_table(rows: Iterable[LiveTopic] = LIVE_TOPICS) -> str:
    """The live topics as a Markdown table (for the README)."""
    out = ["| topic | schema | what |", "|---|---|---|"]
    out += [f"| `{r.topic}` | {r.schema} | {r.what} |" for r in rows]
    return "\n".join(out)


def for_autopilot(port: int, host: str, origin: Origin, scenario, ap,
                  rate_hz: float = VIEW_RATE) -> LiveView:
    """The live view of an autopilot process: its control period, thrusters and hull, and
    the scenario's reference path as the mission line (a MAVLink mission replaces it)."""
    traj = getattr(ap.guidance, "trajectory", None)
    view = LiveView(port, origin, ap.period, VehicleGeometry.of(scenario.nominal), host,
                    rate_hz=rate_hz, mission_ned=sample_path(traj, scenario.duration))
    view.hello = (f"autopilot: {scenario.controller.type} on the {scenario.observer.type} "
                  f"observer at {1 / ap.period:g} Hz; live view at {1 / (view.every * ap.period):g} Hz")
    return view


def add_live_args(ap) -> None:
    """``--foxglove [PORT]`` and ``--foxglove-host`` (the process and the launchers)."""
    ap.add_argument("--foxglove", type=int, nargs="?", const=DEFAULT_PORT, default=None,
                    metavar="PORT", help="serve the live Foxglove view (WebSocket) on "
                    f"127.0.0.1:PORT (default port {DEFAULT_PORT}); open it with "
                    "configs/foxglove/auv.json")
    ap.add_argument("--foxglove-host", default="127.0.0.1", metavar="HOST",
                    help="loopback address to serve the live view on (default 127.0.0.1; "
                         "any other host is refused)")
    ap.add_argument("--foxglove-rate", type=float, default=VIEW_RATE, metavar="HZ",
                    help=f"Hz of simulation time the view is published at (default {VIEW_RATE:g}; "
                         "its cost per control tick scales with it)")


def live_args(args) -> list[str]:
    """The autopilot's command-line options for the live view a launcher was asked for
    (checked here, before any process starts: LiveViewError)."""
    if args.foxglove is None:
        return []
    check_loopback(args.foxglove_host)
    check_port(args.foxglove)
    check_rate(args.foxglove_rate)
    return ["--foxglove", str(args.foxglove), "--foxglove-host", args.foxglove_host,
            "--foxglove-rate", f"{args.foxglove_rate:g}"]


def live_from_args(args) -> Callable | None:
    """None without ``--foxglove``; else ``maker(scenario, ap) -> LiveView`` (the origin is
    the process's ``--origin``). LiveViewError for a host that is not loopback."""
    if args.foxglove is None:
        return None
    host = check_loopback(args.foxglove_host)
    port = check_port(args.foxglove)
    rate = check_rate(args.foxglove_rate)
    try:
        parts = [float(x) for x in args.origin.split(",")]
        origin = Origin(*parts)
    except (TypeError, ValueError):
        raise LiveViewError(f"--origin {args.origin}: expected LAT,LON[,ALT]") from None
    return lambda scenario, ap: for_autopilot(port, host, origin, scenario, ap, rate)
