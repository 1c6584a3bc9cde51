"""``python -m autopilot SCENARIO``: the autopilot as its own process.

A fixed-rate loop (the scenario's controller rate, 50 Hz by default; ``--rate`` up to 400 Hz)
around the autopilot object: drain inbound samples -> observer -> guidance -> controller ->
allocation -> publish the thruster command. Loop statistics (achieved rate, lateness
p50/p99/max, compute time, overruns) are written with the log. No sensor data for
``--sensor-timeout`` s puts it in the safe state (zero thrust), reported; data coming back
leaves it. The log (``autopilot.mcap``; the ``autopilot`` npz chunks with ``--no-mcap``) holds
estimates and the law's internal quantities.

Clocks (contract in auv/hil/protocol.md): realtime runs its own deadline scheduler on the
monotonic clock, with the plant's START time as origin, its threads at SCHED_FIFO priority
``RT_PRIORITY`` where the process may (``--rt-priority``); lockstep steps on each Tick(k) once
every sample it counts has arrived and answers with command(k).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from pathlib import Path

from auv.bus.inbox import Inbox
from auv.bus.transport import open_transport
from auv.bus.wire import AUTOPILOT, END, PLANT, READY, SAFE, SAMPLE_KINDS, START, Codec, Control
from auv.hil.clock import DeadlineScheduler, Histogram, LoopStats, Pacer, quiet_gc, tune_thread
from auv.hil.common import (GuardedSender, ProcessArgs, add_process_args, histogram_ms,
                        load_for_process, log_event, spin_note)
from auv.progname import prog_name
from auv.hil.log import ChunkedLog, NullLog
from auv.hil.mcap_log import add_mcap_args, open_recorder
from auv.hil.stalls import StallMeter
from auv.record.live import LiveViewError, add_live_args, live_from_args
from auv.scenario.sensors import SensorsSpec
from auv.vehicle.messages import (BeaconFix, DepthSample, GnssFix, InsSample, PowerSample,
                               ThrusterCommand)

from autopilot.core import Autopilot, MemoryLog
from autopilot.factory import build_autopilot, launch_pose

GNSS_TIMEOUT = 3.0     # s of control time: a fix within it is a fix now (three 1 Hz periods)
# SCHED_FIFO priority of a realtime loop unless --rt-priority says otherwise: at 400 Hz with
# normal scheduling, 3 ticks in 60 s overran, each when another process had the CPU at the
# tick's wake-up; at FIFO 20, none (benchmarks/bench_hil.py --rt-only)
RT_PRIORITY = 20
# lockstep: the MAVLink side (links, streams, failsafes: all on the wall clock) is polled
# after a tick once this many wall s have passed since the last poll, not after every tick
# (a lockstep run makes 1000-2000 ticks a wall second; a poll costs about 0.1 ms, and its
# fastest default stream is 10 Hz: a requested rate is served up to 200 Hz); realtime polls
# after every tick
MAV_POLL_LOCKSTEP_S = 0.005


def fitted_sensors(sensors: SensorsSpec | None) -> frozenset[str]:
    """The sensor kinds a scenario's sensor suite fits (present and not ``enabled: false``)."""
    if sensors is None:
        return frozenset()
    return frozenset(k for k in SAMPLE_KINDS if k in sensors.kinds)


class AutopilotProcess:
    rt_priority: int = 0          # realtime: SCHED_FIFO priority of the loop (0: normal)

    def __init__(self, pa: ProcessArgs, sensor_timeout: float, rate: float | None,
                 phase: float, lockstep_wait: float = 0.5, mavlink=None, live=None) -> None:
        self.pa = pa
        sc = pa.scenario
        self._warm_up()
        self.rec = open_recorder(sc, pa.out, "autopilot", getattr(pa, "mcap", True))
        # the npz chunks only without the MCAP (--no-mcap), which then is the run's log
        self.log = (ChunkedLog(pa.out, "autopilot", chunk_rows=pa.chunk_rows) if self.rec is None
                    else NullLog(pa.out, "autopilot"))
        self._counters_at = -math.inf                  # sim time of the last /observer/counters
        self._mav_mode: tuple | None = None            # MAVLink (mode, armed, failsafes) logged
        # the MCAP rows of a tick are written after its command is out (``_command``)
        self._sink = None if self.rec is None else self.rec.autopilot_sink(deferred=True)
        self.ap: Autopilot = build_autopilot(sc, self.log if self._sink is None else self._sink)
        if rate is not None:
            self.ap.period = 1.0 / rate
        self.period = self.ap.period
        self.thrusters = self.ap.actuation.thrusters
        self.mav_errors = 0
        self.mav_poll_s = 0.0                          # s spent in the MAVLink poll (stalls)
        self.mav_polls = 0
        self._mav_polled = -math.inf                   # monotonic s of the last poll
        self._mav_poll_every = MAV_POLL_LOCKSTEP_S if pa.clock == "lockstep" else 0.0
        self._loop_cpu = (0.0, 0.0)                    # process CPU s, wall s of the loop
        self.stalls: StallMeter | None = None
        self.sensor_timeout = sensor_timeout
        self.lockstep_wait = lockstep_wait
        self.lockstep_missing = 0
        self.phase = phase
        self.t_tick = -self.period                    # lockstep: time of the last tick taken
        self.next_tick = 0
        self._waited = -1
        self._last_cmd: ThrusterCommand | None = None
        self.command_resends = 0
        self.unexpected_ticks = 0
        # lockstep: a wait ends on a tick (or control), not on each sample before it
        self.inbox = Inbox(Codec(pa.transport.vehicle, pa.transport.n_thr), clock=time.monotonic,
                           horizon=self._horizon,
                           wake_on=("tick", "control") if pa.clock == "lockstep" else None)
        self.bridge = None
        self._arrival = {k: -math.inf for k in SAMPLE_KINDS}   # wall time of the last sample
        self._last_fix = math.nan
        self._last_gnss: GnssFix | None = None         # the receiver's newest fix
        self._last_power: PowerSample | None = None    # the battery monitor's newest reading
        self._loop_summary: dict = {}
        self._loop_summary_at = 0.0
        if mavlink is not None:                        # the vehicle waits for a ground station
            from .mavlink.bridge import MavlinkBridge
            from .mavlink.vehicle import MavlinkVehicle
            eta0, _ = launch_pose(sc)
            self.bridge = MavlinkBridge(self.ap, MavlinkVehicle(mavlink, MavlinkBridge.params()),
                                        mavlink.origin, eta0[:3])
            links = ", ".join(f"{a.host}:{ln.port}" if a.kind == "udpin" else
                              f"udpout {a.host}:{a.port} (from :{ln.port})"
                              for ln in self.bridge.mav.links for a in (ln.address,))
            log_event("autopilot", f"MAVLink on udp {links}; controller "
                      f"{sc.controller.type}, observer {sc.observer.type}")
            self.bridge.mav.report(f"AUV autopilot: {sc.controller.type} on the "
                                   f"{sc.observer.type} observer")
        self.live = live(sc, self.ap) if live is not None else None     # auv.record.live
        truth = ["truth"] if self.live and pa.transport.kind == "zenoh" else []   # (not on CAN)
        self.tr = open_transport(pa.transport, [*SAMPLE_KINDS, "tick", "control", *truth],
                                 self.inbox)
        self._publish = GuardedSender(self.tr, "autopilot")
        self.seen = {k: 0 for k in SAMPLE_KINDS}     # newest seq received per sensor topic
        self.safe = False
        self.safe_events = 0
        self.last_sensor_wall = time.monotonic()
        self.ended = False
        self._stop = False
        self.t0: float | None = None
        self.stats = LoopStats(self.period)
        self.lockstep_waits = 0
        self.lockstep_busy = Histogram()              # s from a tick's arrival to its command sent
        self._early: list = []
        self.scheduling = "normal"                    # the realtime loop's (run: tune_thread)
        self.prelaunch_realtime = False               # lockstep: real time until it first drives
        self._prelaunch = Pacer(1.0)                  # the hold: real time from its first tick
        self.prelaunch_wall_s = 0.0                   # wall time the hold took
        self.first_drive_t: float | None = None       # sim time it first drove

    def _warm_up(self) -> None:
        """Throwaway ticks on a copy before READY, through every path a tick takes: every
        sample kind fed (so each observer branch and numba kernel is loaded or compiled for
        the types the loop passes), ticks with and without new samples, the safe and idle
        commands, saturation, the wire codec both ways, the loop statistics. A first call
        of any of these in the loop would be a stall of ms (auv/hil/stalls.py measures it)."""
        sc = self.pa.scenario
        ap = build_autopilot(sc, MemoryLog())
        eta0, nu0 = launch_pose(sc)
        codec = Codec(self.pa.transport.vehicle, self.pa.transport.n_thr)
        period = ap.period
        for k in range(12):
            t = k * period
            samples = [InsSample(t, t, eta0[3:], nu0[3:], nu0[:3], eta0[:3], seq=k + 1)]
            if k % 3 == 1:
                samples.append(DepthSample(t, t, float(eta0[2]), seq=k + 1))
            if k % 4 == 2:
                samples.append(BeaconFix(t, t, eta0[:3].copy(), 1.0, seq=k + 1))
                samples.append(GnssFix(t, t, eta0[:3].copy(), 2.0, seq=k + 1))
                samples.append(PowerSample(t, t, 16.0, 1.0, 0.0, 1.0, seq=k + 1))
            if k % 2 == 0:                              # ticks without samples too
                for m in samples:
                    codec.decode(codec.encode(m, m.seq), t, expect=m.kind)
                ap.feed(samples)
            u = ap.step(t + period)
            codec.encode(ThrusterCommand(t=t, tick=k, thrust=ap.actuation.thrusters.saturate(u)), k)
        ap.safe_command()
        ap.idle(12 * period)
        st = LoopStats(period)
        st.tick(0.0, 0.0, 0.0)
        st.summary()

    def _horizon(self, kind: str) -> float:
        """Latest plausible time of a message (see Inbox): lockstep, the next tick's time
        (its samples are measured no later); realtime, now plus a clock margin."""
        if kind == "control":
            return float("inf")
        if self.pa.clock == "lockstep":
            return self.t_tick + self.period + 1e-3     # > the CAN time resolution (1e-4 s)
        if self.t0 is None:
            return 0.05
        return time.monotonic() - self.t0 + 0.05

    def _take(self, msgs: list) -> list:
        """Feed samples to the autopilot; return the other messages."""
        rest = []
        for m in msgs:
            if m.kind in self.seen:
                self.ap.feed([m])                      # (the observers ignore power samples)
                self.seen[m.kind] = max(self.seen[m.kind], m.seq)
                self._arrival[m.kind] = time.monotonic()
                if m.kind == "power":                  # not navigation data: no sensor-loss reset
                    if self._last_power is None or m.t_meas >= self._last_power.t_meas:
                        self._last_power = m
                    continue
                self.last_sensor_wall = self._arrival[m.kind]
                if m.kind == "beacon":
                    self._last_fix = m.t_meas
                elif m.kind == "gnss" and (self._last_gnss is None
                                           or m.t_meas >= self._last_gnss.t_meas):
                    self._last_gnss = m
                if self.safe:
                    self.safe = False
                    log_event("autopilot", "sensors back: leaving the safe state")
                    self._mode(m.t_meas, "auto", reason="sensors back")
            elif m.kind == "control" and m.role == PLANT and m.event == END:
                self.ended = True
            elif m.kind == "truth" and self.live is not None:
                self.live.truth(m)                     # for the live view, never the autopilot
            else:
                rest.append(m)
        return rest

    def handshake(self, timeout: float) -> None:
        """Answer the plant's READY with READY until START (in lockstep the first tick also
        counts as START). START carries the time left until the run's origin t0."""
        deadline = time.monotonic() + timeout
        ready_seen = False
        next_ready = 0.0
        while not self._stop:
            now = time.monotonic()
            if now > deadline:
                raise TimeoutError(f"no plant START within {timeout:g} s")
            if ready_seen and now >= next_ready:
                self._publish(Control(t=0.0, event=READY, role=AUTOPILOT, pid=os.getpid()))
                next_ready = now + 0.2
            msgs = self.inbox.drain_stamped(timeout=0.05)
            for i, (t_arr, m) in enumerate(msgs):
                if m.kind == "control" and m.role == PLANT and m.event == READY:
                    ready_seen = True
                elif (m.kind == "control" and m.role == PLANT and m.event == START) or \
                        (m.kind == "tick" and self.pa.clock == "lockstep"):
                    self.t0 = t_arr + (m.t if m.kind == "control" else 0.0)
                    self._early = [x for _, x in msgs[i if m.kind == "tick" else i + 1:]]
                    return
        raise KeyboardInterrupt("stopped by signal")

    def _check_sensors(self, now: float, t: float) -> bool:
        if not self.safe and now - self.last_sensor_wall > self.sensor_timeout:
            self.safe = True
            self.safe_events += 1
            log_event("autopilot", f"SAFE: sensor loss (no data for {self.sensor_timeout:g} s) at "
                      f"t={t:.2f}: zero thrust")
            self._publish(Control(t=t, event=SAFE, role=AUTOPILOT, pid=os.getpid()))
            self._mode(t, "safe", "sensor loss", f"no sensor data for {self.sensor_timeout:g} s")
        return self.safe

    def _mode(self, t: float, mode: str, failsafe: str | None = None, reason: str = "") -> None:
        """The safe state entered or left, into the MCAP (``/events/mode``)."""
        if self.rec is not None:
            self.rec.log_mode(t, mode, None, failsafe, reason)

    def _watch_mavlink_mode(self, t: float) -> None:
        """The MAVLink vehicle's mode, arming and failsafes: a change goes to the MCAP."""
        c = self.bridge.mav.commands
        key = (c.mode, c.armed, tuple(sorted(c.failsafes)))
        if key != self._mav_mode:
            from .mavlink.interface import MODES
            self._mav_mode = key
            name = next((k for k, v in MODES.items() if v == c.mode), str(c.mode))
            self.rec.log_mode(t, name, bool(c.armed), ", ".join(key[2]) or None,
                              "MAVLink vehicle state")

    def _record_tick(self, t: float, tick: int, compute: float, late: float) -> None:
        """``/loop`` each tick, ``/observer/counters`` once a second of sim time."""
        rec, st = self.rec, self.stats
        rec.log_loop(t, tick, compute, late, st.overruns, st.skipped)
        if t - self._counters_at >= 1.0:
            self._counters_at = t
            rec.log_counters(t, self.ap.counters())

    def _command(self, t: float, tick: int, safe: bool = False) -> None:
        """One tick; the command sent is what the thrusters can do (saturated; the plant
        saturates before its lag, so this changes nothing physical, and it fits the frames)."""
        if self.bridge is None:
            u = self.ap.safe_command() if safe else self.ap.step(t)
        else:
            run = self.bridge.before_step(t) and not safe
            u = self.ap.step(t) if run else self.ap.idle(t)
        self._last_cmd = ThrusterCommand(t=t, tick=tick, thrust=self.thrusters.saturate(u))
        self._publish(self._last_cmd)
        if self._sink is not None:
            self._sink.write()                         # the tick's rows, now that u is out
        if self.live is not None:
            self.live.tick_autopilot(t, self.ap, self._last_cmd.thrust, self.safe, self.bridge)
        if self.bridge is not None:
            if time.monotonic() - self._mav_polled >= self._mav_poll_every:
                self._poll_mavlink(t)
            if self.rec is not None:
                self._watch_mavlink_mode(t)

    def _hold_prelaunch(self, t: float) -> None:
        """Until the vehicle first drives (armed in a mode that flies): no faster than real time
        (``--prelaunch-realtime``). Sleeps until the wall time since the first tick has caught
        up with the simulation time since it; the MAVLink side is polled after every tick."""
        if self.bridge is None or self.bridge.driving:
            self.first_drive_t = t
            if self._prelaunch.started is not None:
                self.prelaunch_wall_s = time.monotonic() - self._prelaunch.started
            log_event("autopilot", f"driving at t = {t:.2f} s: from here as fast as the processes "
                      f"go (real time until then, {self.prelaunch_wall_s:.1f} s)")
            return
        self._prelaunch.wait(t)

    def _poll_mavlink(self, t: float) -> None:
        from .mavlink.bridge import SensorHealth
        now = self._mav_polled = time.monotonic()
        self.mav_polls += 1
        if now - self._loop_summary_at > 1.0:         # percentiles once a second, not per tick
            self._loop_summary, self._loop_summary_at = self.stats.summary(), now
        alive = {k: now - a < self.sensor_timeout for k, a in self._arrival.items()}
        alive["beacon"] = now - self._arrival["beacon"] < 30.0
        try:
            self.bridge.after_step(now, t, self._last_cmd.thrust,
                                   SensorHealth(alive["ins"], alive["depth"], alive["beacon"],
                                                self._last_fix, gnss=self._last_gnss,
                                                gnss_alive=self._gnss_alive(t),
                                                power=self._last_power),
                                   self._loop_summary)
        except Exception as exc:                      # the link must never stop the loop
            self.mav_errors += 1
            if self.mav_errors == 1:
                log_event("autopilot", f"MAVLink error (counted): {type(exc).__name__}: {exc}")
        self.mav_poll_s += time.monotonic() - now

    def _gnss_alive(self, t: float) -> bool:
        """A fix measured within ``GNSS_TIMEOUT`` of control time (so: at the surface)."""
        return self._last_gnss is not None and t - self._last_gnss.t_meas < GNSS_TIMEOUT

    def run(self) -> None:
        if self.pa.clock != "lockstep":                # (auv/hil/stalls.py measures each stall)
            notes = tune_thread(self.rt_priority)      # before the writer: it inherits it
            for note in notes:
                log_event("autopilot", note)
            if os.sched_getscheduler(0) == os.SCHED_FIFO:  # what the loop's thread got
                self.scheduling = f"SCHED_FIFO {os.sched_getparam(0).sched_priority}"
            else:
                refused = [n for n in notes if n.startswith("SCHED_FIFO")]
                self.scheduling = f"normal ({refused[0]})" if refused else "normal"
            self.log.start_writer()                    # chunk writes off the loop thread
            quiet_gc()                                 # after the warm-up, before the loop
        self.handshake(self.pa.ready_timeout)
        log_event("autopilot", f"start: {self.pa.clock}, {self.pa.transport.kind}, "
                  f"{1 / self.period:g} Hz{spin_note(self.pa.spin_s)}")
        self.last_sensor_wall = time.monotonic()
        if self.pa.clock == "lockstep":
            self.inbox.spin_s = self.pa.spin_s         # after the handshake: only the ticks' waits
            c0, w0 = time.process_time(), time.monotonic()
            try:
                self._lockstep()
            finally:
                self._loop_cpu = (time.process_time() - c0, time.monotonic() - w0)
        else:
            self._realtime()

    def _lockstep(self) -> None:
        pending: list = []                             # (arrival, tick) received, not yet answered
        t_hs = time.monotonic()
        early = [(t_hs, m) for m in self._early]       # what came with the first tick
        self._early = []
        while not self._stop and not self.ended:
            stamped = early + self.inbox.drain_stamped(timeout=0.0 if early else 0.2)
            early = []
            now = time.monotonic()
            ticks = {id(m): t_arr for t_arr, m in stamped if m.kind == "tick"}
            for m in self._take([m for _, m in stamped]):
                if m.kind != "tick":
                    continue
                if m.tick == self.next_tick - 1 and not pending and self._last_cmd is not None:
                    self._publish(self._last_cmd)      # the plant repeats a tick: our command was lost
                    self.command_resends += 1
                    continue
                if m.tick != self.next_tick + len(pending):
                    self.unexpected_ticks += 1         # not the tick the protocol is at: dropped
                    continue
                pending.append((ticks[id(m)], m))
            if not pending:                            # no tick: the plant may be gone
                self._check_sensors(now, self.t_tick)   # (reported; no command is due)
                continue
            t_arr, tick = pending[0]
            seen = self.seen
            if seen["ins"] < tick.n_ins or seen["depth"] < tick.n_depth or \
                    seen["beacon"] < tick.n_beacon or seen["gnss"] < tick.n_gnss or \
                    seen["power"] < tick.n_power:
                if tick.tick != self._waited:
                    self._waited = tick.tick
                    self.lockstep_waits += 1           # its samples are still on the way
                if now - self.last_sensor_wall < self.lockstep_wait:
                    continue
                self.lockstep_missing += 1             # lost (e.g. a corrupted CAN message)
                if self.lockstep_missing <= 5:
                    log_event("autopilot", f"tick {tick.tick}: samples missing after "
                              f"{self.lockstep_wait:g} s; stepping without them")
            pending.pop(0)
            self.last_sensor_wall = now
            self.t_tick = tick.t
            self.next_tick = tick.tick + 1
            if tick.final:
                break
            if self.safe:
                self.safe = False
                log_event("autopilot", "ticks back: leaving the safe state")
                self._mode(tick.t, "auto", reason="ticks back")
            if self.prelaunch_realtime and self.first_drive_t is None:
                self._hold_prelaunch(tick.t)
            t_start = time.perf_counter()
            self._command(tick.t, tick.tick)           # in lockstep every tick is answered
            compute = time.perf_counter() - t_start
            self.stats.tick(now, 0.0, compute)
            if self.rec is not None:
                self._record_tick(tick.t, tick.tick, compute, 0.0)
            self.lockstep_busy.add(time.monotonic() - t_arr)     # tick in -> command out

    def _realtime(self) -> None:
        sched = DeadlineScheduler(self.period, t0=self.t0 + self.phase)
        self.stats = sched.stats
        log = self.log
        meter = self.stalls = StallMeter(self.period, busy=log.writer_busy,
                                         loop_flush=lambda: log.loop_flush_s)
        meter.start()
        c0, w0 = time.process_time(), time.monotonic()
        try:
            while not self._stop and not self.ended:
                sched.wait()
                now = time.monotonic()
                meter.begin()
                mav0 = self.mav_poll_s
                t = now - self.t0
                self._take(self._early + self.inbox.drain())
                self._early = []
                self._command(t, sched.k, safe=self._check_sensors(now, t))
                end = sched.done()
                meter.tick(sched.tick_deadline, sched.tick_start, end, self.mav_poll_s - mav0)
                if self.rec is not None:
                    self._record_tick(t, sched.k - 1, end - sched.tick_start,
                                      sched.tick_start - sched.tick_deadline)
        finally:
            meter.stop()
            self._loop_cpu = (time.process_time() - c0, time.monotonic() - w0)

    def finish(self) -> dict:
        log_error = None
        try:
            self.log.close()                           # waits for the writer thread
        except OSError as exc:                         # a chunk not written: said, not hidden
            log_error = f"{type(exc).__name__}: {exc}"
            log_event("autopilot", f"log: {log_error}")
        if self.bridge is not None:
            self.bridge.mav.close()
        out = {"loop": self.stats.summary(), "clock": self.pa.clock, "scheduling": self.scheduling,
               "prelaunch_realtime": self.prelaunch_realtime, "prelaunch_wall_s": self.prelaunch_wall_s,
               "first_drive_t": self.first_drive_t,
               "stalls": self.stalls.summary() if self.stalls is not None else None,
               "loop_cpu_s": self._loop_cpu[0], "loop_wall_s": self._loop_cpu[1],
               "log": {**self.log.stats(), "error": log_error},
               "transport": self.pa.transport.kind, "safe_events": self.safe_events,
               "lockstep_waits": self.lockstep_waits, "lockstep_busy_ms": histogram_ms(self.lockstep_busy),
               "lockstep_missing": self.lockstep_missing, **self.inbox.spin_stats(),
               "unexpected_ticks": self.unexpected_ticks,
               "command_resends": self.command_resends, "tx_errors": self._publish.errors, "counters": self.ap.counters(),
               "rx": self.inbox.counters(), "faults": self.ap.ctrl.n_faults,
               "last_fault": self.ap.ctrl.last_fault, "mav_errors": self.mav_errors,
               "mavlink": self.bridge.mav.stats() if self.bridge is not None else None,
               "mavlink_polls": self.mav_polls,
               "live": self.live.stats() if self.live is not None else None}
        (self.pa.out / "autopilot_stats.json").write_text(json.dumps(out, indent=2, default=float))
        if self.rec is not None:                      # /run/end, then the summary and footer
            self._sink.write()
            c = out["counters"]
            self.rec.log_counters(self.t_tick, c)
            self.rec.close(end={"controller_faults": out["faults"], "last_fault": out["last_fault"],
                                "rejected_fixes": c.get("rejected_fixes", 0),
                                "rejected_samples": c.get("rejected_samples", 0), "counters": c,
                                "ticks": out["loop"]["ticks"], "safe_events": self.safe_events},
                           t=max(self.t_tick, 0.0))
        return out

    def close(self) -> None:
        self.tr.close()
        if self.live is not None:
            self.live.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=prog_name("autopilot"), description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_process_args(ap, listen_default=False)
    ap.add_argument("--rate", type=float, default=None,
                    help="realtime control rate, 1..1000 Hz (default: the scenario's; in lockstep "
                         "the plant's ticks set the rate)")
    ap.add_argument("--sensor-timeout", type=float, default=1.0,
                    help="s without sensor data before the safe state (default 1)")
    ap.add_argument("--lockstep-wait", type=float, default=0.5,
                    help="lockstep: s to wait for the samples a tick counts before stepping "
                         "without them (they were lost; default 0.5)")
    ap.add_argument("--prelaunch-realtime", action="store_true",
                    help="lockstep with MAVLink: until the vehicle first drives (armed in a "
                         "mode that flies, e.g. its mission started), answer ticks no faster "
                         "than real time, so that the time a ground station takes to connect, "
                         "upload, arm and start is the same time on the vehicle's clock (auv "
                         "run sets it)")
    ap.add_argument("--mavlink", action="append", default=[], metavar="URL",
                    help="a MAVLink link, repeatable: udpin:127.0.0.1:PORT (a ground station "
                         "sends to it) or udpout:127.0.0.1:PORT (sent to a ground station "
                         "listening there, e.g. QGroundControl or mavproxy.py "
                         "--master=udpin:...); every link gets telemetry, replies go to the "
                         "link asked on; the vehicle then starts disarmed and waits for a "
                         "ground station")
    ap.add_argument("--allow-remote", action="store_true",
                    help="allow --mavlink links on non-loopback addresses (default: loopback only)")
    ap.add_argument("--origin", default="41.1780,-8.5980,0",
                    help="LAT,LON[,ALT] of the NED origin for MAVLink positions and missions")
    ap.add_argument("--mavlink-peer", action="append", default=[], metavar="127.0.0.1:PORT",
                    help="the same as --mavlink udpout:127.0.0.1:PORT; repeatable")
    ap.add_argument("--mavlink-key", type=Path, default=None,
                    help="MAVLink 2 signing key file (32 bytes or 64 hex digits)")
    ap.add_argument("--phase-ms", type=float, default=1.0,
                    help="realtime: tick this long after the sensor instants (default 1 ms)")
    ap.add_argument("--rt-priority", type=int, default=RT_PRIORITY, metavar="N",
                    help="realtime: run the loop (and the process's other threads) at "
                         "SCHED_FIFO priority N, 1..99, so other processes cannot delay its "
                         f"deadlines (default {RT_PRIORITY}; it needs CAP_SYS_NICE: without it "
                         "the loop runs with normal scheduling and says so in its log); 0: "
                         "normal scheduling")
    add_live_args(ap)
    add_mcap_args(ap)
    args = ap.parse_args(argv)
    if args.rate is not None and not 1.0 <= args.rate <= 1000.0:
        print("autopilot: --rate must be within 1..1000 Hz", file=sys.stderr)
        return 2
    pa = load_for_process(args, "autopilot", lambda sc: build_autopilot(sc, MemoryLog()))
    if pa is None:
        return 2
    pa.mcap = not args.no_mcap
    if args.rate is not None and pa.clock == "lockstep":
        print("autopilot: --rate is for the realtime clock; in lockstep the scenario's "
              "controller.rate sets the ticks", file=sys.stderr)
        return 2
    mav_cfg = None
    if args.mavlink or args.mavlink_peer:
        from auv.vehicle.mission import Origin

        from .mavlink.links import parse_link_url
        from .mavlink.vehicle import MavlinkConfig, load_signing_key
        urls = [*args.mavlink, *(f"udpout:{x}" for x in args.mavlink_peer)]
        try:
            for u in urls:
                parse_link_url(u, args.allow_remote)
        except ValueError as exc:
            print(f"autopilot: --mavlink {exc}", file=sys.stderr)
            return 2
        try:
            parts = [float(x) for x in args.origin.split(",")]
            if len(parts) not in (2, 3) or not (-90 <= parts[0] <= 90 and -180 <= parts[1] <= 180):
                raise ValueError(args.origin)
            key = load_signing_key(args.mavlink_key) if args.mavlink_key else None
            fitted = fitted_sensors(pa.scenario.sensors)
            battery = pa.scenario.nominal.battery if "power" in fitted else None
            mav_cfg = MavlinkConfig(Origin(*parts), url=urls[0], links=tuple(urls[1:]),
                                    allow_remote=args.allow_remote, signing_key=key,
                                    gnss="gnss" in fitted,
                                    battery_capacity_ah=battery.capacity_ah if battery else None)
        except (ValueError, OSError) as exc:
            print(f"autopilot: --mavlink/--origin/--mavlink-key: {exc}", file=sys.stderr)
            return 2
    try:
        live = live_from_args(args)                # --foxglove: None, or the view's maker
        proc = AutopilotProcess(pa, args.sensor_timeout, args.rate, args.phase_ms / 1e3,
                                args.lockstep_wait, mav_cfg, live)
    except LiveViewError as exc:                   # not a loopback host, or its port taken
        print(f"autopilot: {exc}", file=sys.stderr)
        return 2
    proc.rt_priority = max(0, min(args.rt_priority, 99))
    proc.prelaunch_realtime = bool(args.prelaunch_realtime) and pa.clock == "lockstep"
    signal.signal(signal.SIGTERM, lambda *_: setattr(proc, "_stop", True))
    code = 0
    try:
        proc.run()
    except (TimeoutError, KeyboardInterrupt) as exc:
        log_event("autopilot", f"stopped: {exc or 'interrupted'}")
        code = 3
    finally:
        stats = proc.finish()
        proc.close()
    lp = stats["loop"]
    log_event("autopilot", f"done: {lp['ticks']} ticks, {lp['rate_hz']:.2f} Hz, lateness p99 "
              f"{lp['lateness_p99_ms']:.2f} ms, overruns {lp['overruns']}, safe events "
              f"{stats['safe_events']}")
    return code


if __name__ == "__main__":
    sys.exit(main())
