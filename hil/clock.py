"""Clocks of the process stack and the loop statistics they keep.

``DeadlineScheduler``: a fixed-rate loop on the monotonic clock. Deadline k is
``t0 + k * period`` (no drift accumulates, unlike ``sleep(period)``); the loop sleeps until
the next deadline. A tick that starts late is run at once and the next deadlines stay where
they were (the mean rate is kept); after a stall longer than ``max_burst`` periods (and
0.1 s) the missed deadlines are skipped (counted) instead of run as a burst of stale ticks.

``LoopStats``: achieved rate, lateness and compute-time percentiles over the whole run in
bounded memory (a fixed histogram of 10 µs bins up to 1 s), and overrun counts.
"""
from __future__ import annotations

import math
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
        self.overruns = 0          # ticks whose compute ran past the next deadline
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
    def __init__(self, period: float, t0: float | None = None, max_burst: int = 10) -> None:
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period}")
        self.period = float(period)
        self.max_late = max(max_burst * self.period, 0.1)
        self.t0 = time.monotonic() if t0 is None else float(t0)
        self.k = 0
        self.stats = LoopStats(self.period)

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
        elif now - d > self.max_late:                    # stalled: skip missed deadlines
            missed = int((now - d) / self.period)
            self.stats.skipped += missed
            self.k += missed
            d = self.deadline
        self._start, self._d = now, d
        return d

    def done(self) -> None:
        """Mark the end of the tick's work (for compute time and overruns)."""
        end = time.monotonic()
        self.stats.tick(self._start, self._start - self._d, end - self._start)
        self.k += 1
