"""The MCAP log of a batch run (``auv sim``): the run's info, then its in-memory histories
written in time order, as the processes write theirs as they go.

A batch run keeps its arrays in memory anyway (the metrics and the plots take them), so it
is logged from them after the run: the loop's timing and its results (bit for bit the
processes' lockstep computation) stay untouched, and the MCAP holds exactly the arrays
``metrics.json`` was computed from. The messages are the bytes the processes' per-call ``Recorder``
methods write, packed a topic at a time (``Recorder.pack_rows``: a batch of rows costs a
few numpy calls, not a few per row) and logged interleaved in time order, as a run writes
them: at each plant step the sensor samples released since the last step, then the truth,
then (at a control tick) the battery, estimate, reference and command.
"""
from __future__ import annotations

import math
from collections import deque
from itertools import repeat
from operator import call

import numpy as np

from auv.record.info import DEFAULT_ORIGIN, recorder_for, run_info  # noqa: F401 (re-exported)
from auv.record import view
from auv.record.recorder import Recorder, measurement_bytes, view_indices
from auv.record.topics import SENSOR_MEASUREMENT, sensor_topic


def _call(fn, _lt, _sink) -> None:
    """The 'logger' of the event stream: its payloads are calls."""
    fn()


def _view_poses(rec: Recorder, topic: str, t: list[float], rows: list[int], eta) -> tuple:
    """The stream of a pose viewer topic at the view rows (rows whose eta is not finite
    are left out, as ``Recorder.view_pose`` leaves them)."""
    if rec.view_logger(topic) is None or not rows:
        return topic, [], []
    E = np.asarray(eta, float)[rows]
    keep = np.isfinite(E).all(axis=1)
    ts = np.asarray(t, float)[rows][keep]
    return topic, ts.tolist(), view.poses_in_frame(ts, view.euler_pose_values(E[keep]))


def record_closed_loop(rec: Recorder, cl, events=None) -> None:
    """Write a ``ClosedLoopResult`` (``auv.batch.closed_loop``) into ``rec`` in time order,
    then its counters and ``/run/end``, and close ``rec``. ``events``: the plant event
    schedule the run applied (its ``log`` of transitions), if any."""
    counters = {k: int(v) for k, v in (cl.counters or {}).items()}
    record_sim(rec, cl.sim, cl.log, events, counters=counters,
               end={"controller_faults": cl.faults, "last_fault": cl.last_fault,
                    "rejected_fixes": cl.rejected_fixes, "rejected_samples": cl.rejected_samples})


def record_sim(rec: Recorder, sim, log: dict | None = None, events=None,
               counters: dict | None = None, end: dict | None = None) -> None:
    """Write a ``SimResult`` (and the autopilot's per-tick ``log``, when closed loop) into
    ``rec`` in time order (see the module docstring), then ``/run/end``; ``rec`` is closed.

    The cdr messages of each topic are packed at once (``Recorder.pack_rows``, the same
    bytes as the per-call methods), then every message is logged in time order: samples (at
    their release time), plant events, truth, viewer topics (at the view rate), battery,
    estimate, reference, command; equal times keep that order."""
    log = log or {}
    T = sim.t
    n = len(T)
    streams: list[tuple[str, list[float], list]] = []     # (topic, times, payloads or calls)
    by_kind: dict[str, list] = {}
    for ss in sim.samples.values():
        for smp in ss:
            by_kind.setdefault(smp.kind, []).append(smp)
    for kind, ss in by_kind.items():
        if kind not in SENSOR_MEASUREMENT:
            continue
        ss.sort(key=lambda x: x.t_avail)
        ta = [x.t_avail for x in ss]
        meas = np.frombuffer(b"".join(measurement_bytes(x) for x in ss), np.float64).reshape(len(ss), -1)
        streams.append((sensor_topic(kind), ta, rec.pack_rows(
            sensor_topic(kind), seq=np.array([x.seq for x in ss], np.uint64),
            t_meas=np.array([x.t_meas for x in ss]), t_arrival=np.array(ta), measurement=meas)))
    transitions = sorted(getattr(events, "log", None) or [], key=lambda tr: tr.t)
    streams.append(("event", [tr.t for tr in transitions],
                    [lambda tr=tr: rec.log_plant_event(tr.t, tr.kind, tr.what, at=tr.at)
                     for tr in transitions]))
    streams.append(("/truth", T.tolist(), rec.pack_rows(
        "/truth", t=T, position=sim.position, quaternion=sim.quaternion, euler=sim.euler,
        nu=sim.nu, thrust=sim.thrust, tau=sim.tau, u=sim.u, b=sim.b)))
    vi = view_indices(T, rec.view_rate)
    tv = T[vi]
    tvl = tv.tolist()
    streams += [(topic, tvl, ps) for topic, ps in rec.view_truth_rows(
        tv, sim.position[vi], sim.quaternion[vi], sim.thrust[vi])]
    tc = log.get("t")
    if tc is not None and len(tc):
        m = len(tc)
        tcl = np.asarray(tc, float).tolist()
        vi = view_indices(tc, rec.view_rate)              # the viewer's ticks (10 Hz)
        if "battery_voltage" in log:
            streams.append(("/truth/battery", tcl, rec.pack_rows(
                "/truth/battery", t=tc, voltage=log["battery_voltage"],
                current=log["battery_current"], remaining=log["battery_remaining"])))
        if "est_eta" in log:
            streams.append(("/estimate", tcl, rec.pack_rows(
                "/estimate", t=tc, eta=log["est_eta"], nu=log["est_nu"],
                fixes_accepted=log["fixes_accepted"], fixes_rejected=log["fixes_rejected"])))
            streams.append(_view_poses(rec, "/viz/estimate", tcl, vi, log["est_eta"]))
        slip = log.get("path_slip")
        streams.append(("/reference", tcl, rec.pack_rows(
            "/reference", t=tc, ref_eta=log["ref_eta"], eta_d=log["eta_d"],
            path_slip=np.full(m, math.nan) if slip is None else slip)))
        streams.append(_view_poses(rec, "/viz/reference", tcl, vi, log["ref_eta"]))
        th = log.get("theta_hat")
        streams.append(("/command", tcl, rec.pack_rows(
            "/command", t=tc, tau_cmd=log["tau_cmd"], u_cmd=log["u_cmd"], tau_obs=log["tau_obs"],
            h_s=log["H_s"], theta_hat=np.zeros((m, 0)) if th is None else th)))
    # one time order over every stream; equal times in the order of the streams above: the
    # loggers and payloads gathered into that order by one object-array index each, so the
    # loop that logs them does nothing else (an event's payload is its call)
    times = np.concatenate([np.asarray(ts, float) for _, ts, _ in streams])
    rank = np.concatenate([np.full(len(ts), i) for i, (_, ts, _) in enumerate(streams)])
    order = np.lexsort((rank, times))
    log_time = np.where(times > 0, np.floor(times * 1e9 + 0.5), 0).astype(np.int64)[order]
    loggers = [_call if topic == "event" else
               rec.view_logger(topic) if topic in view.SCHEMAS else rec.raw_logger(topic)
               for topic, _, _ in streams]
    n_msg = len(times)
    by_stream = np.empty(len(loggers), dtype=object)
    by_stream[:] = loggers
    fn = by_stream[rank[order]]
    pl = np.fromiter((p for _, _, items in streams for p in items), dtype=object, count=n_msg)[order]
    deque(map(call, fn.tolist(), pl.tolist(), log_time.tolist(), repeat(None, n_msg)), maxlen=0)
    for topic, ts, _ in streams:
        if topic != "event" and topic not in view.SCHEMAS:
            rec.counted(topic, len(ts))
    t_end = float(T[-1])
    if sim.diverged_at is not None:
        rec.log_plant_event(sim.diverged_at, "diverged", f"plant diverged at t = {sim.diverged_at:g} s")
    if counters is not None:
        rec.log_counters(t_end, counters)
    rec.close(end={"wall_time_s": sim.wall_time_s, "diverged_at_s": sim.diverged_at,
                   **(end or {}), "counters": counters or {},
                   "ticks": 0 if tc is None else int(len(tc)), "plant_steps": int(n)}, t=t_end)
