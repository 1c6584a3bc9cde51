"""The topics of a run's MCAP log and of the live Foxglove view: one table, read by the
recorder (``auv.record.recorder``), the reader (``auv.record.reader``), the live WebSocket view
and the README.

Times are simulation time: every message's log_time (and publish_time) is its ``t`` in ns.

Encodings, chosen by measured cost per message on the 2-core machine (``benchmarks/bench_record.py``):

- ``cdr``: numeric topics written at a control tick or faster. Schema encoding ``ros2msg``
  (the text of ``Topic.ros2msg()``), messages little-endian CDR (XCDR1) packed by hand:
  every field is 8 bytes wide or a multiple (float64, float64[N], uint64; a ``float64[]``
  sequence is its uint32 count padded to 8 bytes, then the doubles), so a message is a
  4-byte header and one ``ndarray.tobytes()``. Foxglove (files and WebSocket) decodes it
  natively; the Plot panel takes ``/truth.position[2]``. A few us per message, against
  ~47 us for a JSON dict.
- ``json``: events and rare messages (schema encoding ``jsonschema``, an object).
- ``protobuf``: the Foxglove well-known messages of the viewer topics (``foxglove.*``), with
  the SDK's schemas, packed by ``auv.record.pb`` (the SDK's own bytes, tested), at
  ``VIEW_RATE`` (not every tick); ``/log`` and ``/viz/mission`` through the SDK's channels.

``writer`` says who writes the topic: ``plant`` (the plant process, or the batch run for it),
``autopilot`` (the autopilot process, or the batch run for it), ``ground`` (the station on
``auv run``), ``any`` (every recorder: its own run info and end).
"""
from __future__ import annotations

from dataclasses import dataclass

VIEW_RATE = 10.0            # Hz of sim time: the viewer topics (foxglove.*) are decimated to it
FRAME_WORLD = "world"       # Foxglove's z-up root frame
FRAME_NED = "ned"           # the NED frame (x north, y east, z down): world rotated pi about x
FRAME_BODY = "base_link"    # the vehicle's body frame (x forward, y starboard, z down)


@dataclass(frozen=True)
class Field:
    name: str
    type: str                # ros2msg type: float64, float64[N], float64[], uint64, string
    doc: str                 # what it is, with its unit


@dataclass(frozen=True)
class Topic:
    name: str
    schema: str              # schema name (``auv/...`` ours, ``foxglove.*`` well-known)
    encoding: str            # message encoding: cdr, json or protobuf
    rate: str                # when a message is written
    writer: str              # plant, autopilot, ground or any
    holds: str               # what it holds
    fields: tuple[Field, ...] = ()

    @property
    def per_tick(self) -> bool:
        """One message per control tick (the tests count them)."""
        return self.rate == "control tick"

    def ros2msg(self) -> str:
        """The ros2msg schema text of a ``cdr`` topic (one ``type name`` line per field)."""
        if self.encoding != "cdr":
            raise ValueError(f"{self.name}: no ros2msg schema for encoding {self.encoding!r}")
        return "".join(f"{f.type} {f.name}\n" for f in self.fields)


def _f(name: str, type_: str, doc: str) -> Field:
    return Field(name, type_, doc)


T = _f("t", "float64", "s, simulation time of the message")

# the measurement vector of each sensor kind (``/sensor/<kind>.measurement``), in its order
SENSOR_MEASUREMENT: dict[str, tuple[str, ...]] = {
    "ins": ("phi", "theta", "psi", "p", "q", "r", "u", "v", "w", "x_dr", "y_dr", "z_dr"),
    "depth": ("depth",),
    "beacon": ("north", "east", "down", "sigma"),
    "gnss": ("north", "east", "down", "sigma"),
    "power": ("voltage", "current", "consumed_ah", "remaining"),
}

_SENSOR_FIELDS = (
    _f("kind", "string", "sensor kind (ins, depth, beacon, gnss, power)"),
    _f("seq", "uint64", "the sensor's sequence number"),
    _f("t_meas", "float64", "s, time the quantity was measured"),
    _f("t_arrival", "float64", "s, time the sample was released to the autopilot (log_time)"),
    _f("measurement", "float64[]", "the kind's values, in the order of SENSOR_MEASUREMENT"),
)

_TOPICS: tuple[Topic, ...] = (
    # --- truth (plant) ---------------------------------------------------------------------
    Topic("/truth", "auv/Truth", "cdr", "plant step", "plant",
          "the plant's true state after each step, the forces it applied and the command it held",
          (T, _f("position", "float64[3]", "m, NED position of the body origin"),
           _f("quaternion", "float64[4]", "body -> NED, scalar first (w, x, y, z)"),
           _f("euler", "float64[3]", "rad, (phi, theta, psi) ZYX"),
           _f("nu", "float64[6]", "body velocities (u, v, w m/s; p, q, r rad/s)"),
           _f("thrust", "float64[]", "N, actual thruster forces (empty: ideal actuator)"),
           _f("tau", "float64[6]", "N, N m: generalised force applied"),
           _f("u", "float64[]", "command held over the step that ends at t (N, or tau)"),
           _f("b", "float64[6]", "current bias (N, N m)"))),
    Topic("/truth/battery", "auv/Battery", "cdr", "control tick", "plant",
          "the battery's true state at each control tick (with a battery on the plant)",
          (T, _f("voltage", "float64", "V, terminal voltage"), _f("current", "float64", "A drawn"),
           _f("remaining", "float64", "state of charge, 0..1"))),
    # --- sensors (as released) -------------------------------------------------------------
    *(Topic(f"/sensor/{kind}", "auv/SensorSample", "cdr", "per sample", "plant",
            f"each {kind} sample as released (measurement and arrival times)", _SENSOR_FIELDS)
      for kind in SENSOR_MEASUREMENT),
    # --- autopilot, per control tick -------------------------------------------------------
    Topic("/estimate", "auv/Estimate", "cdr", "control tick", "autopilot",
          "the observer's estimate and its cumulative position-fix counts",
          (T, _f("eta", "float64[6]", "estimated pose (m NED, rad ZYX)"),
           _f("nu", "float64[6]", "estimated body velocities"),
           _f("fixes_accepted", "float64", "position fixes taken so far"),
           _f("fixes_rejected", "float64", "position fixes rejected so far"))),
    Topic("/reference", "auv/Reference", "cdr", "control tick", "autopilot",
          "the guidance reference and the law's desired pose (desired attitude in eta_d[3:])",
          (T, _f("ref_eta", "float64[6]", "reference pose (m NED, rad)"),
           _f("eta_d", "float64[6]", "desired pose the law tracks (m, rad)"),
           _f("path_slip", "float64", "s, the bounded law's path-clock slip (NaN: none)"))),
    Topic("/command", "auv/Command", "cdr", "control tick", "autopilot",
          "the law's force, the command sent, the force the observer is told, H_s",
          (T, _f("tau_cmd", "float64[6]", "N, N m: the law's generalised force"),
           _f("u_cmd", "float64[]", "command sent (thruster N, or tau for the ideal actuator)"),
           _f("tau_obs", "float64[6]", "N, N m: applied force told to the observer"),
           _f("h_s", "float64", "J, shaped Hamiltonian H_s"),
           _f("theta_hat", "float64[]", "adaptive estimates (empty: not adaptive)"))),
    Topic("/loop", "auv/LoopStats", "cdr", "control tick", "autopilot",
          "the autopilot process's loop statistics (not in batch runs: no clock)",
          (T, _f("tick", "float64", "control tick number k"),
           _f("compute_s", "float64", "s of wall time the tick took"),
           _f("lateness_s", "float64", "s the tick started after its deadline"),
           _f("overruns", "float64", "ticks so far that overran their period"),
           _f("skipped_deadlines", "float64", "deadlines skipped so far after stalls"))),
    # --- events and rare messages (json) ---------------------------------------------------
    Topic("/observer/counters", "auv/Counters", "json", "1 Hz and at the end", "autopilot",
          "the autopilot's cumulative counters (observer, controller): {t, counters: {...}}"),
    Topic("/events/plant", "auv/PlantEvent", "json", "event", "plant",
          "plant events as applied and divergence: {t, at, kind, what}"),
    Topic("/events/mode", "auv/ModeChange", "json", "event", "autopilot",
          "mode changes and failsafes: {t, mode, armed, failsafe, reason}"),
    Topic("/mavlink/ground", "auv/Mavlink", "json", "per message", "ground",
          "the MAVLink messages the ground station saw (auv run): {t, name, sysid, fields}"),
    Topic("/run/info", "auv/RunInfo", "json", "start", "any",
          "what the run is: source, scenario name and file, control rate, plant step, t_settle, "
          "t_metrics_end, thrusters (n, f_min, f_max, positions, directions), hull, origin"),
    Topic("/run/end", "auv/RunEnd", "json", "end", "any",
          "how it ended: wall_time_s, diverged_at_s, controller_faults, last_fault, counters"),
    # --- viewer (Foxglove well-known messages, VIEW_RATE) ----------------------------------
    Topic("/tf", "foxglove.FrameTransforms", "protobuf", "view rate", "plant",
          "world -> ned (pi about x) and ned -> base_link (the true pose)"),
    Topic("/viz/pose", "foxglove.PoseInFrame", "protobuf", "view rate", "plant",
          "the vehicle's true pose in ned (3D panel; its history is the track)"),
    Topic("/viz/estimate", "foxglove.PoseInFrame", "protobuf", "view rate", "autopilot",
          "the estimated pose in ned"),
    Topic("/viz/reference", "foxglove.PoseInFrame", "protobuf", "view rate", "autopilot",
          "the reference pose in ned"),
    Topic("/viz/scene", "foxglove.SceneUpdate", "protobuf", "view rate", "plant",
          "the vehicle in base_link: hull as a capsule (cylinder + 2 spheres), thrust arrows"),
    Topic("/viz/fix", "foxglove.LocationFix", "protobuf", "view rate", "plant",
          "the true position as latitude / longitude / altitude from the NED origin (Map panel)"),
    Topic("/viz/mission", "foxglove.GeoJSON", "protobuf", "event", "autopilot",
          "the mission's waypoints as a GeoJSON line (Map panel)"),
    Topic("/log", "foxglove.Log", "protobuf", "event", "any",
          "plant events, mode changes and failsafes as text (Log panel)"),
)

TOPICS: dict[str, Topic] = {tp.name: tp for tp in _TOPICS}


def sensor_topic(kind: str) -> str:
    """The topic of a sensor kind's samples."""
    return f"/sensor/{kind}"


def table_markdown() -> str:
    """The topics table as Markdown (for the README)."""
    rows = ["| topic | schema | encoding | rate | writer | holds |", "|---|---|---|---|---|---|"]
    for tp in _TOPICS:
        rows.append(f"| `{tp.name}` | {tp.schema} | {tp.encoding} | {tp.rate} | {tp.writer} | {tp.holds} |")
    return "\n".join(rows)
