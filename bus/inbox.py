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
"""
from __future__ import annotations

import queue
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable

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
                 horizon: Callable[[str], float] | None = None) -> None:
        self.codec = codec
        self.clock = clock
        self.horizon = horizon
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self.stats: dict[str, TopicStats] = {}
        self._last: dict[str, tuple[float, int]] = {}    # kind -> (t, seq) of the newest accepted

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
        ``kind``; True when it was accepted."""
        t_arr = self.clock()
        try:
            msg = self.codec.decode(bytes(payload), t_arr, expect=kind) \
                if isinstance(payload, (bytes, bytearray, memoryview)) else payload
            t = float(getattr(msg, spec_of(msg).time_attr))
            seq = int(getattr(msg, "seq", 0))
        except WireError as exc:
            self.reject(kind, exc.reason)
            return False
        except Exception:                       # anything else a payload can provoke
            self.reject(kind, "malformed")
            return False
        if self.horizon is not None and t > self.horizon(kind):
            self.reject(kind, "future")
            return False
        with self._lock:
            last = self._last.get(kind)
            if kind != "control" and last is not None and (t < last[0] or seq <= last[1]):
                self._stats(kind).bad["stale"] += 1        # older than accepted, or a repeat
                return False
            self._last[kind] = (t, seq)
            self._stats(kind).ok += 1
        self._q.put((t_arr, msg))
        return True

    def drain(self, timeout: float = 0.0) -> list[Any]:
        """All queued messages; with ``timeout`` > 0 wait that long for the first one."""
        return [m for _, m in self.drain_stamped(timeout)]

    def drain_stamped(self, timeout: float = 0.0) -> list[tuple[float, Any]]:
        """As ``drain``, with each message's arrival stamp: [(t_arrival, msg), ...]."""
        out: list[tuple[float, Any]] = []
        if timeout > 0:
            try:
                out.append(self._q.get(timeout=timeout))
            except queue.Empty:
                return out
        while True:
            try:
                out.append(self._q.get_nowait())
            except queue.Empty:
                return out

    def counters(self) -> dict[str, dict[str, int]]:
        with self._lock:
            return {k: {"ok": s.ok, **dict(s.bad)} for k, s in sorted(self.stats.items())}

    def dropped(self) -> int:
        with self._lock:
            return sum(s.dropped for s in self.stats.values())
