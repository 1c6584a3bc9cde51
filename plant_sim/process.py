"""``python -m plant_sim SCENARIO``: the plant simulator as its own process.

Plant + sensor models; each sensor's samples are published when they are released (own rate,
latency, dropout); thruster commands are received, the last one is held, and thrust is zeroed
when none arrived for ``--cmd-timeout`` s (as an ESC does). Truth goes to the log
(``plant.mcap``; the ``plant`` npz chunks with ``--no-mcap``) and, decimated, on the ``truth``
topic (for live views and scoring only).

Clocks (see ../hil/protocol.md for the lockstep contract):
- realtime: one plant step per ``dt`` of wall time (deadline scheduler, monotonic clock);
- lockstep: publish Tick(k) carrying the samples released since Tick(k-1) (one transmission),
  wait for command(k), integrate the control period, repeat; the log rows and the truth of the
  period are written after Tick(k+1) is out, while the autopilot computes. Deterministic; as
  fast as the two processes allow, or at most ``--speedup X`` times real time (a tick is sent
  no sooner than one control period / X after the one before; pacing changes no value).

``--mission FILE`` (a scripted mission, configs/missions/*.yaml): the plant applies the
mission's plant events (beacon outage, current change, thruster failure, sensor dropout,
battery drain; see plant_sim/events.py) after each step, as ``simulate(..., events=...)`` does;
each transition is logged and listed in plant_stats.json["events"].
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np

from auv.bus.inbox import Inbox
from auv.bus.transport import open_transport
from auv.bus.wire import AUTOPILOT, END, PLANT, READY, SAMPLE_KINDS, START, Codec, Control, Tick
from auv.hil.clock import DeadlineScheduler, Histogram, Pacer
from auv.hil.common import (GuardedSender, ProcessArgs, add_process_args, histogram_ms,
                        load_for_process, log_event, speedup_error, spin_note)
from auv.progname import prog_name
from auv.hil.log import ChunkedLog, NullLog
from auv.hil.mcap_log import add_mcap_args, open_recorder
from sensors.config import build_sensors
from auv.vehicle.messages import ThrusterCommand

from .build import build_plant                  # scenario -> Plant (same as the batch run)
from .events import TOL as EVENT_TOL, EventError, EventSchedule
from .integrator import plant_kernel
from .plant import Plant, PlantDiverged
from .simulate import SensorSuite, control_steps


def load_mission_events(path: Path) -> EventSchedule:
    """The plant's events of a scripted mission (the only place the plant reads the mission
    format, ``auv.scenario.missions``: at the process edge)."""
    from auv.scenario.missions import load_mission
    return EventSchedule(load_mission(path).events_for("plant"))


MAX_PACED_GAP_S = 0.25          # --speedup: the longest wall gap allowed between two ticks


class PlantProcess:
    def __init__(self, pa: ProcessArgs, events: EventSchedule | None = None) -> None:
        self.pa = pa
        sc = self.sc = pa.scenario
        self.plant: Plant = build_plant(sc)
        self.sensors = build_sensors(sc.sensors, sc.seed, self.plant.battery)
        self.suite = SensorSuite(self.sensors)
        self.events = events if events is not None else EventSchedule()
        for note in self.events.check(self.plant, self.sensors):
            log_event("plant", note)
        self.every = control_steps(1.0 / sc.control_rate, sc.dt)
        self.n_steps = int(round(sc.duration / sc.dt))
        self._warm_up()
        self.inbox = Inbox(Codec(pa.transport.vehicle, pa.transport.n_thr), clock=time.monotonic,
                           horizon=self._horizon)
        self.tr = open_transport(pa.transport, ["thrusters", "control"], self.inbox)
        self._publish = GuardedSender(self.tr, "plant")
        self.rec = open_recorder(sc, pa.out, "plant", getattr(pa, "mcap", True))   # plant.mcap
        # the npz chunks only without the MCAP (--no-mcap), which then is the run's log
        self.log = (ChunkedLog(pa.out, "plant", chunk_rows=pa.chunk_rows) if self.rec is None
                    else NullLog(pa.out, "plant"))
        self.u = np.zeros(self.plant.n_u)
        self.cmd_t = float("nan")                     # time of the command held (its tick's t)
        self.published = {k: 0 for k in SAMPLE_KINDS}
        self.cmd_timeouts = 0
        self.commands = 0
        self.stale_commands = 0
        self._ins_pub: deque = deque()               # (t_meas, wall) of INS samples, for latency
        self.latency = Histogram()
        self.tick_resends = 0
        self.lockstep_wait = Histogram()              # s from Tick(k) sent to command k in
        self.lockstep_work = Histogram()              # s from command k in to Tick(k+1) sent
        self._cmd_arrival = 0.0                       # arrival stamp of the last command taken
        self.t0: float | None = None
        self.speedup = pa.speedup                     # lockstep: at most X times real time
        self._pacer = Pacer(pa.speedup) if pa.speedup else None
        self.sched_stats: dict = {}
        self._stop = False

    def _horizon(self, kind: str) -> float:
        """Latest plausible time of a message (see Inbox): a command is for now or earlier
        (lockstep: exactly now; realtime: plus a clock margin)."""
        if kind == "control":
            return float("inf")
        if self.pa.clock == "lockstep":
            return self.plant.t + 1e-3                 # > the CAN time resolution (1e-4 s)
        return (time.monotonic() - self.t0 if self.t0 is not None else 0.0) + 0.05

    def _warm_up(self) -> None:
        """Load the compiled kernel before the run (not counted as a stall). On a cold numba
        cache its first call starts the background compile (auv/jit.py): lockstep steps
        with the interpreted kernel meanwhile, a realtime clock waits for the compiled one."""
        p = build_plant(self.sc)
        p.step(np.zeros(p.n_u))
        _ = p.state
        if self.pa.clock != "lockstep":
            plant_kernel.wait()

    def _record(self) -> None:
        p = self.plant
        if self.rec is None:                          # --no-mcap: the npz row
            self.log.append(t=p.t, x=p.x.copy(), u=self.u.copy(), b=p.current.b.copy(),
                            cmd_t=self.cmd_t)
        else:
            self.rec.log_state(p.state, self.u)

    def _tick(self, k: int, final: bool = False) -> Tick:
        n = self.published
        return Tick(t=self.plant.t, tick=k, n_ins=n["ins"], n_depth=n["depth"], n_beacon=n["beacon"],
                    n_gnss=n["gnss"], n_power=n["power"], final=final)

    def _apply_events(self) -> None:
        """The scripted events due by now (after a step, before the sensors are polled)."""
        for tr in self.events.apply(self.plant.t, self.plant, self.sensors):
            log_event("plant", f"t={tr.t:.3f}: event {tr.kind} {tr.what}")
            if self.rec is not None:
                self.rec.log_plant_event(tr.t, tr.kind, tr.what, at=tr.at)

    def _publish_samples(self, wall: float | None = None) -> None:
        for smp in self.suite.poll(self.plant):
            self._publish(smp)
            self.published[smp.kind] += 1
            if self.rec is not None:
                self.rec.log_sample(smp)
            if wall is not None and smp.kind == "ins":
                self._ins_pub.append((smp.t_meas, time.monotonic()))

    def _take_command(self, msg: ThrusterCommand, wall: float) -> None:
        self.u = np.array(msg.thrust, dtype=float)
        self.cmd_t = msg.t
        self.commands += 1
        while self._ins_pub and self._ins_pub[0][0] <= msg.t + 1e-9:
            t_meas, w = self._ins_pub.popleft()
            if not self._ins_pub or self._ins_pub[0][0] > msg.t + 1e-9:
                self.latency.add(wall - w)          # newest sample this command could have used

    def handshake(self, timeout: float) -> None:
        """READY until the autopilot answers READY; then START (its t is the wall time origin)."""
        deadline = time.monotonic() + timeout
        next_ready = 0.0
        while not self._stop:
            now = time.monotonic()
            if now > deadline:
                raise TimeoutError(f"no autopilot READY within {timeout:g} s")
            if now >= next_ready:
                self._publish(Control(t=0.0, event=READY, role=PLANT, pid=os.getpid()))
                next_ready = now + 0.2
            for m in self.inbox.drain(timeout=0.05):
                if m.kind == "control" and m.role == AUTOPILOT and m.event == READY:
                    return
        raise KeyboardInterrupt("stopped by signal")

    def _start(self, lead: float = 0.3) -> float:
        """START, repeated every 0.1 s until the origin t0 (monotonic) comes; each carries the
        time left until t0, so the clocks of different machines need not agree."""
        t0 = time.monotonic() + lead
        while True:
            left = t0 - time.monotonic()
            if left <= 0:
                return t0
            self._publish(Control(t=left, event=START, role=PLANT, pid=os.getpid()))
            time.sleep(min(0.1, left))

    def run(self) -> dict:
        pa = self.pa
        self.handshake(pa.ready_timeout)
        self.t0 = self._start()
        log_event("plant", f"start: {pa.clock}, {pa.transport.kind}, {self.sc.duration:g} s"
                  f"{spin_note(pa.spin_s)}")
        self._apply_events()                 # events at the start time act on the first step
        self._record()
        wall0, cpu0 = time.perf_counter(), time.process_time()
        self.diverged = None
        try:
            if pa.clock == "lockstep":
                self.inbox.spin_s = pa.spin_s            # after the handshake: only the ticks' waits
                self._lockstep()
            else:
                self._realtime(self.t0)
        except PlantDiverged as exc:
            self.diverged = str(exc)
            if self.rec is not None:
                self.rec.log_plant_event(self.plant.t, "diverged", self.diverged)
        finally:
            self.wall = time.perf_counter() - wall0
            self.cpu = time.process_time() - cpu0             # all threads (transport too)
            self._publish(Control(t=self.plant.t, event=END, role=PLANT, pid=os.getpid()))
        return self.stats()

    def stats(self) -> dict:
        """Written to plant_stats.json, also when the run stopped early."""
        wall = getattr(self, "wall", 0.0)
        out = {
            "sim_time_s": self.plant.t, "wall_time_s": wall, "cpu_time_s": getattr(self, "cpu", 0.0),
            "real_time_factor": self.plant.t / max(wall, 1e-9), "diverged": getattr(self, "diverged", None),
            "commands": self.commands, "stale_commands": self.stale_commands,
            "cmd_timeouts": self.cmd_timeouts, "tx_errors": self._publish.errors,
            "tick_resends": self.tick_resends, "speedup": self.speedup,
            "paced_s": self._pacer.waited_s if self._pacer is not None else 0.0,
            "lockstep_wait_ms": histogram_ms(self.lockstep_wait),
            "lockstep_work_ms": histogram_ms(self.lockstep_work),
            **self.inbox.spin_stats(),
            "sensors": {k: {"rate_hz": s.rate_hz, "measured": s.n_measured, "dropped": s.n_dropped,
                            "published": self.published[k], "burst_dropped": s.n_burst_dropped,
                            "outage": s.n_outage, "outage_lost": s.n_outage_lost,
                            **({"submerged": s.n_submerged, "reacquiring": s.n_reacquiring}
                               if k == "gnss" else {})}
                        for k, s in self.sensors.items()},
            "events": self.events.records(),
            "battery": self._battery_stats(),
            "rx": self.inbox.counters(),
            "sensor_to_command_ms": {"p50": 1e3 * self.latency.percentile(50),
                                     "p99": 1e3 * self.latency.percentile(99),
                                     "max": 1e3 * self.latency.max, "n": self.latency.n},
            "loop": self.sched_stats,
        }
        (self.pa.out / "plant_stats.json").write_text(json.dumps(out, indent=2, default=float))
        return out

    def _battery_stats(self) -> dict | None:
        b = self.plant.battery
        if b is None:
            return None
        return {"consumed_ah": b.consumed_ah, "remaining": b.soc, "voltage": b.voltage,
                "current": b.current, "capacity_ah": b.cfg.capacity_ah, "overload_steps": b.n_overload}

    # -- lockstep ----------------------------------------------------------------------------
    def _wait_command(self, k: int, tick: Tick) -> ThrusterCommand:
        """Command k; Tick(k) is sent again every ``resend_s`` without it (a lossy bus can
        drop the tick or the command: the autopilot answers a repeated tick with its last
        command)."""
        deadline = time.monotonic() + self.pa.cmd_timeout
        resend_s = 0.25
        next_resend = time.monotonic() + resend_s
        while not self._stop:
            now = time.monotonic()
            left = deadline - now
            if left <= 0:
                raise TimeoutError(f"lockstep: no command for tick {k} within {self.pa.cmd_timeout:g} s")
            if now >= next_resend:
                self._publish(tick)
                self.tick_resends += 1
                next_resend = now + resend_s
            for t_arr, m in self.inbox.drain_stamped(timeout=min(left, next_resend - now, 0.5)):
                if m.kind == "thrusters":
                    if m.tick == k:
                        self._cmd_arrival = t_arr
                        return m
                    self.stale_commands += 1
        raise KeyboardInterrupt("stopped by signal")

    def _lockstep(self) -> None:
        """One transmission each way per control tick: Tick(k) carries the samples released
        since Tick(k-1) (``publish_batch``: one zenoh payload, or one burst of CAN frames);
        the command answers it. What no one waits for (the log rows, the truth) is done
        after Tick(k) is out, while the autopilot computes."""
        k = 0
        step = 0
        samples: list = []                            # released since the last tick
        # what the steps since then leave for the logs: the npz rows (--no-mcap) or, for the
        # MCAP, each step's state and the command it held
        rows: list | None = [] if self.rec is None else None
        truths: list = []
        states: list | None = [] if self.rec is not None else None
        pacer = self._pacer
        try:
            while step < self.n_steps and not self._stop:
                tick = self._tick(k)
                if pacer is not None:                 # (the work is counted without the wait)
                    t_ready = time.monotonic()
                    pacer.wait(tick.t)
                self._publish.batch([*samples, tick])
                t_sent = time.monotonic()
                if k:
                    self.lockstep_work.add((t_sent if pacer is None else t_ready) - self._cmd_arrival)
                if states is not None:
                    self.rec.log_samples(samples)     # as released: with Tick(k), now out
                samples = []
                self._flush(rows, truths, states)
                cmd = self._wait_command(k, tick)
                self.lockstep_wait.add(self._cmd_arrival - t_sent)
                self._take_command(cmd, time.monotonic())
                u = self.u.copy()                     # held for the whole control period
                p = self.plant
                left = min(self.every, self.n_steps - step)
                while left:
                    # the steps up to the next sensor sample, event or published truth in one
                    # call (Plant.advance): before that step they would have nothing to do
                    te = self.pa.truth_every
                    w = min(left, te - step % te, p.steps_until(self.suite.next_event),
                            p.steps_until(self.events.next_time, EVENT_TOL))
                    Y = p.advance(self.u, w)
                    m = Y.shape[0]
                    step += m
                    left -= m
                    if rows is not None:
                        nx, nb = p.x.size, p.current.b.size
                        for tj, y in zip(p.times(m).tolist(), Y):
                            rows.append((tj, y[:nx].copy(), u, y[nx + 9:nx + 9 + nb].copy(),
                                         self.cmd_t))
                    else:                                 # the tick's truth: one block at _flush
                        states.append(Y.copy())
                    self._apply_events()
                    for smp in self.suite.poll(p):
                        samples.append(smp)
                        self.published[smp.kind] += 1
                    if step % te == 0:
                        truths.append(p.state)
                k += 1
            self._publish.batch([*samples, self._tick(k, final=True)])
            if states is not None:
                self.rec.log_samples(samples)
        finally:                                      # also when the plant diverged
            self._flush(rows, truths, states)

    def _flush(self, rows: list | None, truths: list, states: list | None = None) -> None:
        """Log what the control period held back, in step order, and empty the lists: the npz
        ``rows`` (as ``_record`` writes them) or the MCAP's ``/truth`` of each (state, command
        held); then publish the truth states."""
        if rows:
            for t, x, u, b, cmd_t in rows:
                self.log.append(t=t, x=x, u=u, b=b, cmd_t=cmd_t)
            rows.clear()
        if states:                                    # the steps since the last tick, u held
            Y = states[0] if len(states) == 1 else np.concatenate(states)
            self.rec.log_truth_rows(u=self.u, **self.plant.truth_rows(Y))
            states.clear()
        for st in truths:
            self._publish(st)
        truths.clear()

    # -- realtime ----------------------------------------------------------------------------
    def _realtime(self, t0: float) -> None:
        # the plant never skips a step: after a stall it catches up, so sim time stays wall time
        self.log.start_writer()                        # chunk writes off the loop (auv/hil/log.py)
        sched = DeadlineScheduler(self.plant.dt, t0=t0 + self.plant.dt, max_burst=10 ** 9)
        last_cmd = t0
        timed_out = False
        for step in range(self.n_steps):
            if self._stop:
                break
            sched.wait()
            now = time.monotonic()
            for t_arr, m in self.inbox.drain_stamped():
                if m.kind == "thrusters":
                    self._take_command(m, t_arr)
                    last_cmd = now
                    if timed_out:
                        log_event("plant", f"t={self.plant.t:.2f}: commands again")
                        timed_out = False
            if now - last_cmd > self.pa.cmd_timeout and not timed_out:
                timed_out = True
                self.cmd_timeouts += 1
                log_event("plant", f"t={self.plant.t:.2f}: no command for {self.pa.cmd_timeout:g} s: "
                          "thrust zeroed")
            if timed_out:
                self.u = np.zeros(self.plant.n_u)
            self.plant.step(self.u)
            self._record()
            self._apply_events()
            self._publish_samples(wall=now)
            if (step + 1) % self.pa.truth_every == 0:
                self._publish(self.plant.state)
            sched.done()
        self.sched_stats = sched.stats.summary()

    def close(self) -> None:
        if self.rec is not None:                       # /run/end, summary and footer
            self.rec.close(end={"wall_time_s": getattr(self, "wall", 0.0),
                                "diverged_at_s": self.plant.t if getattr(self, "diverged", None)
                                else None, "plant_steps": self.rec.counts.get("/truth", 0)},
                           t=self.plant.t)
        self.tr.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=prog_name("plant_sim"), description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_process_args(ap, listen_default=True)
    ap.add_argument("--cmd-timeout", type=float, default=0.5,
                    help="s without a thruster command before thrust is zeroed (realtime) or the "
                         "lockstep run is abandoned (default 0.5; lockstep uses at least 10)")
    ap.add_argument("--truth-every", type=int, default=20, help="publish truth every N plant steps")
    ap.add_argument("--mission", type=Path, default=None,
                    help="scripted mission YAML whose plant events (beacon outage, current change, "
                         "thruster failure, sensor dropout, battery drain) the plant applies")
    ap.add_argument("--speedup", type=float, default=None, metavar="X",
                    help="lockstep: at most X times real time (e.g. 1 to watch a run in a ground "
                         "station at the vehicle's pace; default: as fast as the processes go)")
    add_mcap_args(ap)
    args = ap.parse_args(argv)
    pa = load_for_process(args, "plant",
                          lambda sc: build_sensors(sc.sensors, sc.seed, build_plant(sc).battery))
    if pa is None:
        return 2
    events = None
    if args.mission is not None:
        from auv.scenario.missions import MissionFileError
        try:
            events = load_mission_events(args.mission)
        except (MissionFileError, EventError, OSError) as exc:
            print(f"plant: mission error: {exc}", file=sys.stderr)
            return 2
    if not args.cmd_timeout > 0 or args.truth_every < 1:
        print("plant: --cmd-timeout must be > 0 and --truth-every >= 1", file=sys.stderr)
        return 2
    if (msg := speedup_error(args.speedup, pa.clock)) is not None:
        print(f"plant: --speedup {msg}", file=sys.stderr)
        return 2
    gap = 1.0 / pa.scenario.control_rate / args.speedup if args.speedup is not None else 0.0
    if gap > MAX_PACED_GAP_S:
        print(f"plant: --speedup {args.speedup:g} would send a tick every {gap:.2g} s, more than "
              f"{MAX_PACED_GAP_S:g} s apart (the autopilot takes a 1 s silence for sensor loss)",
              file=sys.stderr)
        return 2
    pa.speedup = args.speedup
    pa.cmd_timeout = max(args.cmd_timeout, 10.0) if pa.clock == "lockstep" else args.cmd_timeout
    pa.truth_every = args.truth_every
    pa.mcap = not args.no_mcap
    try:
        proc = PlantProcess(pa, events)
    except EventError as exc:
        print(f"plant: mission error: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, lambda *_: setattr(proc, "_stop", True))
    try:
        stats = proc.run()
    except (TimeoutError, KeyboardInterrupt) as exc:
        log_event("plant", f"stopped: {exc or 'interrupted'}")
        proc.stats()
        return 3
    finally:
        proc.log.close()
        proc.close()
    log_event("plant", f"done: {stats['sim_time_s']:.1f} s simulated in {stats['wall_time_s']:.1f} s "
              f"({stats['real_time_factor']:.1f}x)")
    return 0 if stats["diverged"] is None else 1


if __name__ == "__main__":
    sys.exit(main())
