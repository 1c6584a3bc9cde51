"""Common timing of the sensor models: own rate, dropout, latency queue, own RNG.

A sensor is polled with the plant truth at each plant step. When its next scheduled
measurement time has come it measures (``t_meas`` = the plant time), may drop the sample,
and queues it until ``t_avail = t_meas + latency``; ``poll`` returns the samples that have
become available by now. Schedules are t0 + k / rate (no accumulated drift).
"""
from __future__ import annotations

import heapq
import itertools

import numpy as np

from vehicle.messages import PlantState, SensorSample


class PeriodicSensor:
    kind = "sensor"

    def __init__(self, rate_hz: float, rng: np.random.Generator, dropout: float = 0.0,
                 t0: float = 0.0) -> None:
        if not rate_hz > 0:
            raise ValueError(f"{self.kind}: rate must be > 0 Hz, got {rate_hz}")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"{self.kind}: dropout must be in [0, 1), got {dropout}")
        self.rate_hz = float(rate_hz)
        self.dropout = float(dropout)
        self.rng = rng
        self._t0 = t0
        self._k = 0
        self._queue: list[tuple[float, int, SensorSample]] = []
        self._seq = itertools.count()
        self.n_measured = 0
        self.n_dropped = 0

    @property
    def next_meas(self) -> float:
        return self._t0 + self._k / self.rate_hz

    @property
    def next_event(self) -> float:
        """Earliest time at which ``poll`` may have something to do."""
        t = self.next_meas
        return min(t, self._queue[0][0]) if self._queue else t

    def poll(self, truth: PlantState, tol: float = 1e-9) -> list[SensorSample]:
        t = truth.t
        if self.next_meas <= t + tol:
            # one measurement per poll, even if a plant step spans several sensor periods
            self._k = int(np.floor((t + tol - self._t0) * self.rate_hz)) + 1
            self.n_measured += 1
            dropped = self.dropout > 0 and self.rng.random() < self.dropout
            sample = self.measure(truth)   # measured even when dropped: same RNG stream either way
            if dropped:
                self.n_dropped += 1
            else:
                heapq.heappush(self._queue, (sample.t_avail, next(self._seq), sample))
        out = []
        while self._queue and self._queue[0][0] <= t + tol:
            out.append(heapq.heappop(self._queue)[2])
        return out

    def measure(self, truth: PlantState) -> SensorSample:  # pragma: no cover - abstract
        raise NotImplementedError
