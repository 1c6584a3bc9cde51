"""What the observers share: the estimate they return, the interface, and the bookkeeping of
inputs that come from a bus (late, duplicated, out of order, malformed).

Every observer x_hat(t) = update(t, samples, tau) follows the same rules for its inputs:
- a sample with a non-finite t_meas is rejected (``rejected_samples``, or ``rejected_fixes``
  for a position fix: beacon or GNSS); its other fields are checked by the observer itself;
- within one ``samples`` list, each channel (INS, depth, beacon, GNSS) is taken in t_meas order; the
  list positions of the channels are kept, so in-order input is processed exactly as it came;
- on the INS and depth channels only the newest sample counts: a sample older than the newest
  one already taken on its channel is ignored (``out_of_order``), one with the same t_meas is a
  repeat and is ignored (``duplicates``);
- ``update(t)`` with t earlier than the observer's time (``time_backwards``) returns the current
  estimate unchanged; its samples are kept and taken at the next call whose t is not earlier
  (at most ``MAX_DEFERRED``; beyond that the oldest are dropped, ``deferred_dropped``);
- a non-finite tau is replaced by the last finite one, zeros at the start (``bad_tau``).
"""
from __future__ import annotations

import bisect
import math
from collections import deque
from typing import Callable, Iterable, NamedTuple, Protocol, Sequence, runtime_checkable

import numpy as np

from auv.vehicle.messages import BeaconFix, DepthSample, GnssFix, InsSample, SensorSample

FIX_TYPES = (BeaconFix, GnssFix)   # horizontal position fixes: the fused observer and the EKF
                                   # take both alike (their sigma, the same gate)
T_TOL = 1e-9                 # s, an update at t >= observer.t - T_TOL is not "time going back"
MAX_DEFERRED = 1000          # samples kept from calls with time going back
COUNTERS = ("rejected_samples", "rejected_fixes", "out_of_order", "duplicates",
            "time_backwards", "bad_tau", "deferred_dropped")


class Estimate(NamedTuple):
    """An observer's output (a named tuple: built on every tick, at a third of a frozen
    dataclass's cost)."""

    t: float
    eta: np.ndarray          # (6,) NED position and Euler angles
    nu: np.ndarray           # (6,) body velocities


@runtime_checkable
class Observer(Protocol):
    """What the autopilot (and later the bus adapter) needs from any observer."""

    t: float

    def update(self, t: float, samples: Sequence[SensorSample], tau: np.ndarray) -> Estimate:
        """Take the samples, run to time t with the applied tau held, return x_hat(t)."""
        ...

    def counters(self) -> dict[str, int]:
        """Input bookkeeping counts: at least the keys of ``COUNTERS``."""
        ...


def all_finite(*arrays: np.ndarray) -> bool:
    """True if every entry of the (small) arrays is finite: the same answer as
    ``np.all(np.isfinite(a))`` for each, checked on Python floats (a few numpy calls on a 3-vector
    cost more than the check itself; the observers make it on every sample, every tick)."""
    for a in arrays:
        if not all(map(math.isfinite, a.ravel().tolist())):
            return False
    return True


_CHANNELS = {InsSample: "ins", DepthSample: "depth", BeaconFix: "beacon", GnssFix: "gnss"}


def channel(s: SensorSample) -> str:
    """'ins', 'depth', 'beacon' or 'gnss' (the channel whose samples are ordered together)."""
    c = _CHANNELS.get(type(s))
    if c is not None:
        return c
    if isinstance(s, InsSample):
        return "ins"
    if isinstance(s, DepthSample):
        return "depth"
    if isinstance(s, BeaconFix):
        return "beacon"
    if isinstance(s, GnssFix):
        return "gnss"
    return type(s).__name__


def time_ordered(samples: Iterable[SensorSample]) -> list[SensorSample]:
    """Each channel's samples sorted by t_meas (stable), put back in the list positions that
    channel held: the order between channels is the arrival order; in-order input is unchanged."""
    out = list(samples)
    if len(out) < 2:
        return out
    last: dict[str, float] = {}
    for s in out:                    # the usual case: already in order, nothing to sort
        c, t = channel(s), s.t_meas
        if t < last.get(c, -math.inf):
            break
        last[c] = t
    else:
        return out
    slots: dict[str, list[int]] = {}
    for i, s in enumerate(out):
        slots.setdefault(channel(s), []).append(i)
    for idx in slots.values():
        for i, s in zip(idx, sorted((out[i] for i in idx), key=lambda s: s.t_meas)):
            out[i] = s
    return out


class Ledger:
    """One observer's input bookkeeping (see the module doc): counters, the newest t_meas taken
    per channel, the last finite tau and the samples deferred from calls with time going back."""

    def __init__(self, extra: Sequence[str] = ()) -> None:
        self.n: dict[str, int] = dict.fromkeys((*COUNTERS, *extra), 0)
        self._newest: dict[str, float] = {}
        self._tau = np.zeros(6)
        self._tau_list = [0.0] * 6
        self._deferred: deque = deque()

    def counters(self) -> dict[str, int]:
        return dict(self.n)

    def finite_tau(self, tau: np.ndarray) -> np.ndarray:
        """tau as a float64 array of 6 if every entry is finite (a copy, remembered), else the
        last finite tau (zeros before the first): the remembered copy itself (callers only read
        it). A tau of another size counts as bad too."""
        tau = np.asarray(tau, dtype=float).ravel()
        if len(tau) == 6 and all(map(math.isfinite, tau.tolist())):
            self._tau = tau.copy()
            return self._tau
        self.n["bad_tau"] += 1
        return self._tau

    def finite_tau_list(self, tau) -> list[float]:
        """``finite_tau`` as a list of 6 floats, for the scalar per-tick code (an observer uses
        this or ``finite_tau``, not both); a tau of another size counts as bad too."""
        tl = tau.tolist() if isinstance(tau, np.ndarray) and tau.ndim == 1 else \
            np.asarray(tau, dtype=float).ravel().tolist()
        if len(tl) == 6 and all(map(math.isfinite, tl)):
            self._tau_list = tl
            return tl
        self.n["bad_tau"] += 1
        return list(self._tau_list)

    def going_back(self, t: float, t_obs: float, samples: Sequence[SensorSample]) -> bool:
        """True (counted, samples deferred) if t is earlier than the observer's time t_obs."""
        if not t < t_obs - T_TOL:
            return False
        self.n["time_backwards"] += 1
        for s in samples:
            if len(self._deferred) >= MAX_DEFERRED:
                self._deferred.popleft()
                self.n["deferred_dropped"] += 1
            self._deferred.append(s)
        return True

    def release(self, samples: Sequence[SensorSample]) -> list[SensorSample]:
        """The deferred samples (oldest call first), then the new ones."""
        if not self._deferred:
            return list(samples)
        out = [*self._deferred, *samples]
        self._deferred.clear()
        return out

    def admit(self, samples: Iterable[SensorSample]) -> list[SensorSample]:
        """The samples with a finite t_meas, time-ordered per channel; the others counted."""
        ok = []
        for s in samples:
            if math.isfinite(s.t_meas):
                ok.append(s)
            else:
                self.n["rejected_fixes" if isinstance(s, FIX_TYPES) else "rejected_samples"] += 1
        return time_ordered(ok)

    def is_new(self, s: SensorSample) -> bool:
        """False (counted) if s is older than, or a repeat of, the newest taken on its channel."""
        newest = self._newest.get(channel(s))
        if newest is None or s.t_meas > newest:
            return True
        self.n["out_of_order" if s.t_meas < newest else "duplicates"] += 1
        return False

    def take_new(self, s: SensorSample) -> bool:
        """``is_new(s)`` and, if so, ``taken(s)`` (one channel look-up)."""
        c = channel(s)
        newest = self._newest.get(c)
        if newest is None or s.t_meas > newest:
            self._newest[c] = s.t_meas
            return True
        self.n["out_of_order" if s.t_meas < newest else "duplicates"] += 1
        return False

    def taken(self, s: SensorSample) -> None:
        """Record s as used by the observer (its channel's newest t_meas)."""
        c = channel(s)
        self._newest[c] = max(s.t_meas, self._newest.get(c, -math.inf))


class History:
    """A short, time-ordered record of a vector (e.g. a position estimate), for comparing a
    late measurement with the estimate at its own measurement time (latency compensation).
    Rows are kept as float tuples (a tick appends one without numpy); ``at`` returns arrays."""

    def __init__(self, t0: float, x0: np.ndarray, span_s: float) -> None:
        self.span_s = float(span_s)
        self._t: list[float] = [float(t0)]
        self._x: list[tuple] = [tuple(np.asarray(x0, dtype=float).tolist())]

    @property
    def oldest(self) -> float:
        return self._t[0]

    def append(self, t: float, x) -> None:
        """Append row x (an array, or a tuple of floats) at time t; drop what is older than
        span_s before t (keeping at least two rows)."""
        self._t.append(float(t))
        self._x.append(x if type(x) is tuple else                     # floats already
                       tuple(np.asarray(x, dtype=float).ravel().tolist()))
        cut = 0
        while cut < len(self._t) - 2 and self._t[cut] < t - self.span_s:
            cut += 1
        if cut:
            del self._t[:cut], self._x[:cut]

    def at(self, t: float) -> np.ndarray | None:
        """Linear interpolation at t; the newest value past the end; None before the start."""
        if t < self._t[0] - 1e-9:
            return None
        if t >= self._t[-1]:
            return np.array(self._x[-1])
        i = max(1, bisect.bisect_left(self._t, t))         # = np.searchsorted(self._t, t)
        t0, t1 = self._t[i - 1], self._t[i]
        w = 0.0 if t1 == t0 else (t - t0) / (t1 - t0)
        x0, x1 = np.array(self._x[i - 1]), np.array(self._x[i])
        return x0 + w * (x1 - x0)


def take_fix(obs, fix, update: Callable) -> None:
    """``update(fix)`` for an observer with ``accepted_fixes`` and a ``Ledger`` ``_book``; a GNSS
    fix is also counted on its own (``gnss_accepted`` / ``gnss_rejected``)."""
    before = obs.accepted_fixes
    update(fix)
    if isinstance(fix, GnssFix):
        obs._book.n["gnss_accepted" if obs.accepted_fixes > before else "gnss_rejected"] += 1


class FixBookkeeping:
    """The counters of an observer that takes beacon fixes itself (EKF, Lyapunov), read from
    its ``Ledger`` (``self._book``) and its ``accepted_fixes``."""

    _book: Ledger
    accepted_fixes: int

    @property
    def rejected_fixes(self) -> int:
        return self._book.n["rejected_fixes"]

    @property
    def n_rejected(self) -> int:
        """Malformed INS / depth samples (same as ``counters()["rejected_samples"]``)."""
        return self._book.n["rejected_samples"]

    def counters(self) -> dict[str, int]:
        return {**self._book.counters(), "accepted_fixes": self.accepted_fixes}
