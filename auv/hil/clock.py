"""Clocks of the process stack and the loop statistics they keep.

``DeadlineScheduler``: a fixed-rate loop on the monotonic clock. Deadline k is
``t0 + k * period`` (no drift accumulates, unlike ``sleep(period)``); the loop sleeps until
the next deadline. A tick that starts late (less than one period) is run at once and the next
deadlines stay where they were. After a stall that let more than ``max_burst`` further
deadlines pass, one tick is run at once and the other missed deadlines are skipped (counted
in ``skipped``), so the loop is back on its grid at the next deadline instead of running a
burst of catch-up ticks on the same stale inputs. ``max_burst=0`` (the default, the
autopilot's) skips every missed deadline; a very large ``max_burst`` (the plant's) catches
up every step, so simulation time stays wall time.

Counting (``LoopStats``): a tick's lateness is its start minus the first deadline it serves
(after a stall: the first missed deadline, so the stall shows in full); an overrun is a tick
whose lateness plus compute time passed the next deadline; one stall is therefore one
overrun, one large lateness sample and ``skipped`` missed deadlines, and
``ticks + skipped_deadlines`` is the number of deadlines that passed.

``LoopStats``: achieved rate, lateness and compute-time percentiles over the whole run in
bounded memory (a fixed histogram of 10 µs bins up to 1 s), and overrun counts.

``Pacer``: a lockstep loop kept to at most a given multiple of real time (the plant's
``--speedup``, the autopilot's real time before launch).
"""
from __future__ import annotations

import gc
import math
import os
import sys
import time

import numpy as np


class Histogram:
    """Percentiles of a non-negative quantity in bounded memory (bin width ``res`` s)."""

    def __init__(self, res: float = 1e-5, top: float = 1.0) -> None:
        self.res = res
        self.counts = np.zeros(int(top / res) + 1, dtype=np.int64)
        self.n = 0
        self.max = 0.0

    def add(self, x: float) -> None:
        x = max(0.0, x)
        self.counts[min(int(x / self.res), self.counts.size - 1)] += 1
        self.n += 1
        self.max = max(self.max, x)

    def percentile(self, p: float) -> float:
        if self.n == 0:
            return float("nan")
        k = int(np.searchsorted(np.cumsum(self.counts), math.ceil(p / 100.0 * self.n)))
        return (k + 0.5) * self.res


class LoopStats:
    def __init__(self, period: float) -> None:
        self.period = period
        self.lateness = Histogram()
        self.compute = Histogram()
        self.ticks = 0
        self.overruns = 0          # ticks that ended past the next deadline (late + compute)
        self.skipped = 0           # deadlines skipped after a stall
        self.t_first: float | None = None
        self.t_last: float | None = None

    def tick(self, t_wall: float, late: float, compute: float) -> None:
        if self.t_first is None:
            self.t_first = t_wall
        self.t_last = t_wall
        self.ticks += 1
        self.lateness.add(late)
        self.compute.add(compute)
        if late + compute > self.period:
            self.overruns += 1

    def summary(self) -> dict[str, float]:
        span = (self.t_last - self.t_first) if self.ticks > 1 else float("nan")
        return {
            "ticks": self.ticks,
            "rate_hz": (self.ticks - 1) / span if self.ticks > 1 and span > 0 else float("nan"),
            "target_rate_hz": 1.0 / self.period,
            "lateness_p50_ms": 1e3 * self.lateness.percentile(50),
            "lateness_p99_ms": 1e3 * self.lateness.percentile(99),
            "lateness_max_ms": 1e3 * self.lateness.max,
            "compute_p50_ms": 1e3 * self.compute.percentile(50),
            "compute_p99_ms": 1e3 * self.compute.percentile(99),
            "compute_max_ms": 1e3 * self.compute.max,
            "overruns": self.overruns,
            "skipped_deadlines": self.skipped,
        }


class DeadlineScheduler:
    def __init__(self, period: float, t0: float | None = None, max_burst: int = 0) -> None:
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period}")
        if max_burst < 0:
            raise ValueError(f"max_burst must be >= 0, got {max_burst}")
        self.period = float(period)
        self.max_burst = int(max_burst)
        self.t0 = time.monotonic() if t0 is None else float(t0)
        self.k = 0
        self.stats = LoopStats(self.period)
        self._start = self._d = self.t0

    @property
    def tick_deadline(self) -> float:
        """The first deadline the current tick serves (monotonic s; see ``wait``)."""
        return self._d

    @property
    def tick_start(self) -> float:
        """When the current tick started (monotonic s)."""
        return self._start

    @property
    def deadline(self) -> float:
        return self.t0 + self.k * self.period

    def wait(self) -> float:
        """Sleep until the next deadline; returns it (monotonic s). Marks the tick start."""
        d = self.deadline
        now = time.monotonic()
        if now < d:
            time.sleep(d - now)
            now = time.monotonic()
        else:
            missed = int((now - d) / self.period)        # later deadlines that passed too
            if missed > self.max_burst:                  # stalled: skip them, run one tick
                self.stats.skipped += missed
                self.k += missed
        self._start, self._d = now, d                    # lateness from the first missed one
        return self.deadline

    def done(self) -> float:
        """Mark the end of the tick's work (for compute time and overruns); returns it."""
        end = time.monotonic()
        self.stats.tick(self._start, self._start - self._d, end - self._start)
        self.k += 1
        return end


SWITCH_INTERVAL = 1e-4    # s: how long a thread waits for the GIL before it asks for it


class Pacer:
    """At most ``speed`` times real time, for a loop stamped with simulation time: ``wait(t)``
    sleeps until the wall time since the origin has caught up with (t - t_origin) / speed. The
    first call sets the origin; a call that is late already returns at once and moves the
    origin to it, so the loop never bursts to catch up (no stretch goes faster than ``speed``)."""

    def __init__(self, speed: float = 1.0) -> None:
        if not speed > 0:
            raise ValueError(f"pacing speed must be > 0, got {speed}")
        self.speed = float(speed)
        self.started: float | None = None      # monotonic s of the first call
        self.waited_s = 0.0                    # wall s slept
        self._origin: tuple[float, float] | None = None     # (monotonic s, simulation s)

    def wait(self, t: float) -> None:
        now = time.monotonic()
        if self._origin is None:
            self.started, self._origin = now, (now, t)
            return
        due = self._origin[0] + (t - self._origin[1]) / self.speed
        if now < due:
            time.sleep(due - now)
            self.waited_s += due - now
        else:
            self._origin = (now, t)


def tune_thread(priority: int = 0) -> list[str]:
    """Make the calling thread (a realtime loop) wake on time; returns notes on what could not
    be done (the loop runs anyway).

    - timer slack 1 us (``prctl(PR_SET_TIMERSLACK)``; Linux' default 50 us adds to every
      sleep's wake-up);
    - GIL switch interval ``SWITCH_INTERVAL`` instead of 5 ms, so that a woken loop waits at
      most about that long for a thread holding the GIL (the log writer, the transport's
      receive thread) instead of up to 5 ms;
    - ``priority`` > 0: ``SCHED_FIFO`` at that priority (1..99) for every thread of the
      process, so other processes on the machine no longer delay the loop's wake-up. Every
      thread, not only the loop's: a thread holding the GIL (the transport's receive threads,
      which run Python callbacks; the log writer) must not be preempted by another process
      while the loop waits for it. Threads started later inherit it. Needs CAP_SYS_NICE; the
      kernel's RT throttling (``sched_rt_runtime_us``) still leaves the other processes 5 %.
    """
    notes = []
    sys.setswitchinterval(SWITCH_INTERVAL)
    try:
        import ctypes
        if ctypes.CDLL(None, use_errno=True).prctl(29, 1000, 0, 0, 0) != 0:   # PR_SET_TIMERSLACK
            notes.append("timer slack: prctl failed")
    except (OSError, AttributeError) as exc:          # not Linux
        notes.append(f"timer slack: {exc}")
    if priority > 0:
        param = os.sched_param(min(int(priority), 99))
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, param)        # this thread first
        except (OSError, AttributeError) as exc:
            notes.append(f"SCHED_FIFO {priority}: {exc} (normal scheduling)")
            return notes
        try:
            tids = [int(x) for x in os.listdir("/proc/self/task")]
        except OSError:
            tids = []
        for tid in tids:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            except OSError:                           # a thread that just ended
                pass
    return notes


def quiet_gc() -> None:
    """Garbage collection for a realtime loop, called once after its warm-up: collect, then
    ``gc.freeze()`` every object alive (the modules, the models, the compiled kernels), so
    no later collection scans them again; young collections stay automatic."""
    gc.collect()
    gc.freeze()
