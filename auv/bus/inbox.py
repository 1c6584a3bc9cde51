"""The receiving side of every transport: arrival stamps, validation counters, time order.

A transport's receive thread hands each payload to ``Inbox.put`` (zenoh: bytes per key; CAN:
a message already reassembled from frames). ``put`` stamps the arrival with the receiver's
own clock, decodes and checks it, and queues only good messages; a bad one is counted per
topic with its reason (size, version, type, vehicle, nonfinite, range, stale, future) and
dropped. ``horizon(kind)``, when given, is the latest time a message of that kind can
plausibly carry (the receiver's notion of now): a later one is counted as ``future`` and
dropped, so that one forged or corrupted message with a far-future time cannot make every
real message after it look stale.
It never raises into the transport's thread. The owner's loop takes messages with ``drain``
(non-blocking or with a timeout), in arrival order.

A payload on a carrier topic holds several messages (a lockstep tick with the samples it
carries, ``wire.CARRIES``): each is checked and counted under its own kind, and the good ones
are queued together. ``wake_on`` names the kinds whose arrival ends a ``drain`` wait (a
lockstep loop waits for its tick or command, not for each sample before it); the wait is a C
queue, so a wake costs one futex, not a Python condition variable. ``spin_s`` > 0 (lockstep
loops with cores to spare, ``spin_default``): a wait first polls that long before it sleeps.
"""
from __future__ import annotations

import os
import queue
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

from .wire import Codec, WireError, spec_of


@dataclass
class TopicStats:
    ok: int = 0
    bad: Counter = field(default_factory=Counter)

    @property
    def dropped(self) -> int:
        return sum(self.bad.values())


class Inbox:
    def __init__(self, codec: Codec, clock: Callable[[], float] = time.monotonic,
                 horizon: Callable[[str], float] | None = None,
                 wake_on: Iterable[str] | None = None) -> None:
        self.codec = codec
        self.clock = clock
        self.horizon = horizon
        # kinds whose arrival ends a drain's wait (None: any); a lockstep loop waits for its
        # tick or command only, not for every sample that comes before it
        self.wake_on = frozenset(wake_on) if wake_on is not None else None
        self._q: deque = deque()                 # batches [(t_arrival, msg), ...], arrival order
        self._wake: queue.SimpleQueue = queue.SimpleQueue()   # one token per waking batch
        self._lock = threading.Lock()
        self.stats: dict[str, TopicStats] = {}
        self._last: dict[str, tuple[float, int]] = {}    # kind -> (t, seq) of the newest accepted
        # s a waiting drain polls (yielding the core between polls) before it sleeps: a lockstep
        # loop whose answer comes within it wakes on a core that stayed busy (``spin_default``)
        self.spin_s = 0.0
        self.spins = 0                           # waits that ended while polling
        self.spin_misses = 0                     # waits that polled all of spin_s, then slept

    def _stats(self, kind: str) -> TopicStats:
        st = self.stats.get(kind)
        if st is None:
            st = self.stats[kind] = TopicStats()
        return st

    def reject(self, kind: str, reason: str) -> None:
        with self._lock:
            self._stats(kind).bad[reason] += 1

    def put(self, kind: str, payload: bytes | Any) -> bool:
        """Take one payload (bytes, or a decoded message from a frame codec) for topic
        ``kind``; True when it was accepted (a payload carrying several messages: all of
        them). The messages of one payload are queued together."""
        t_arr = self.clock()
        try:
            if isinstance(payload, (bytes, bytearray, memoryview)):
                items = self.codec.decode_many(bytes(payload), t_arr, kind)
            else:
                items = [(kind, payload)]
            for _, msg in items:            # what the checks below read, before any is taken
                if not isinstance(msg, WireError):
                    float(getattr(msg, spec_of(msg).time_attr)), int(getattr(msg, "seq", 0))
        except WireError as exc:
            self.reject(kind, exc.reason)
            return False
        except Exception:                       # anything else a payload can provoke
            self.reject(kind, "malformed")
            return False
        batch = []
        wake = False
        with self._lock:
            for k, msg in items:
                if isinstance(msg, WireError):
                    self._stats(k).bad[msg.reason] += 1
                    continue
                t = float(getattr(msg, spec_of(msg).time_attr))
                seq = int(getattr(msg, "seq", 0))
                if self.horizon is not None and t > self.horizon(k):
                    self._stats(k).bad["future"] += 1
                    continue
                last = self._last.get(k)
                # a repeat: an older time, a seq not newer, or (unnumbered: truth) the same time
                if k != "control" and last is not None and (t < last[0] or seq <= last[1]
                                                            and (seq > 0 or t <= last[0])):
                    self._stats(k).bad["stale"] += 1          # older than accepted, or a repeat
                    continue
                self._last[k] = (t, seq)
                self._stats(k).ok += 1
                batch.append((t_arr, msg))
                wake = wake or self.wake_on is None or k in self.wake_on
        if batch:
            self._q.append(batch)
            if wake:
                self._wake.put(None)
        return len(batch) == len(items)

    def drain(self, timeout: float = 0.0) -> list[Any]:
        """All queued messages; with ``timeout`` > 0 wait that long for the first one (with
        ``wake_on``: for the first of those kinds, then take everything queued)."""
        return [m for _, m in self.drain_stamped(timeout)]

    def drain_stamped(self, timeout: float = 0.0) -> list[tuple[float, Any]]:
        """As ``drain``, with each message's arrival stamp: [(t_arrival, msg), ...]."""
        out: list[tuple[float, Any]] = []
        wake, q = self._wake, self._q
        end = time.monotonic() + timeout if timeout > 0 else 0.0
        if self.spin_s > 0 and timeout > 0 and wake.empty():
            self._spin(min(self.spin_s, timeout))
        while True:
            if timeout > 0 and wake.empty():             # nothing that ends a wait is queued
                left = end - time.monotonic()
                if left > 0:
                    try:
                        wake.get(timeout=left)
                    except queue.Empty:
                        pass
            while True:                                  # tokens of what is taken now
                try:
                    wake.get_nowait()
                except queue.Empty:
                    break
            while q:
                out.extend(q.popleft())
            if out or timeout <= 0 or time.monotonic() >= end:
                return out

    def _spin(self, spin_s: float) -> None:
        """Poll for a waking batch for up to ``spin_s``, giving the core to any other thread
        between polls (``os.sched_yield`` releases the GIL, so the transport's thread that
        delivers the batch runs at once)."""
        wake, clock, yield_ = self._wake, time.perf_counter, os.sched_yield
        until = clock() + spin_s
        while wake.empty():
            if clock() >= until:
                self.spin_misses += 1
                return
            yield_()
        self.spins += 1

    def spin_stats(self) -> dict[str, float | int]:
        """The polling's figures for a stats file: µs per wait, waits that ended while polling,
        waits that polled all of it."""
        return {"lockstep_spin_us": round(self.spin_s * 1e6, 3), "spins": self.spins,
                "spin_misses": self.spin_misses}

    def counters(self) -> dict[str, dict[str, int]]:
        with self._lock:
            return {k: {"ok": s.ok, **dict(s.bad)} for k, s in sorted(self.stats.items())}

    def dropped(self) -> int:
        with self._lock:
            return sum(s.dropped for s in self.stats.values())


def spin_default(cpus: int, spin_us: float = 200.0) -> float:
    """µs a lockstep loop's waits poll before they sleep, by default: ``spin_us`` on a machine
    of 4 or more usable CPUs (the two processes and their transport threads each have a core
    while the other side computes), else 0. On the 2-core machine, idle, 200 µs made a lockstep
    tick 10-16 % faster for 33 % more CPU (``benchmarks/bench_hil.py``); with its cores taken
    (a test run on three workers) that CPU would be taken from the other processes, so there
    it is only what ``--spin-us`` asks."""
    return float(spin_us) if cpus >= 4 else 0.0
