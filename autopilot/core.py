"""The autopilot object: observer -> guidance -> controller -> allocation, one control tick at
a time. The batch runner and the autopilot process both drive this object and nothing else
assembles those parts.

Contract:
- ``feed(samples)`` hands it time-stamped sensor samples (any order; they are sorted by
  measurement time when the tick uses them);
- ``step(t)`` runs one control tick at time t and returns the actuator command (thruster
  forces in N, or the generalised force for the ideal actuator);
- it never sees the truth: the observer starts from a configured launch pose, and the plant
  state reaches it only as sensor samples. ``step(t, feedback=(eta, nu))`` exists for the
  batch state-feedback studies ("case 1" of chapter 6); the processes never pass it.
The generalised force the observers are told is the command through the thruster saturation
and the thrusters' first-order lag (``ThrusterLag``: the nominal vehicle's time constant,
discretised exactly over the control period), i.e. what the plant applies; the laws are told
the saturated command (``SafeController.applied``, no lag: it bounds their integrators).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Protocol

import numpy as np

from autopilot.actuation_kernel import actuate
from autopilot.allocation import PriorityAllocator
from autopilot.control.base import SafeController
from autopilot.guidance.guidance import Guidance
from autopilot.observers.base import Estimate, Observer
from auv.jit import as_kernel_array
from auv.vehicle.messages import SensorSample
from auv.vehicle.thrusters import ThrusterGeometry

_RANK = {"ins": 0, "depth": 1, "beacon": 2, "gnss": 3, "power": 4}   # power: the observers ignore it


def canonical_order(samples: list[SensorSample]) -> list[SensorSample]:
    """Samples sorted by (t_meas, sensor, seq): the same order in-process and over a bus."""
    return sorted(samples, key=lambda s: (s.t_meas, _RANK.get(s.kind, 9), s.seq))


class LogSink(Protocol):
    """Where the autopilot writes its log row, once per tick. A sink may also have
    ``append_row(keys, values)`` (the row without a dict: ``values[i]`` is column ``keys[i]``,
    the same keys tuple object on every row of one shape); the autopilot uses it when present."""

    def append(self, **row: Any) -> None: ...


class ThrusterLag:
    """The thrusters' first-order lag f' = (sat(u) - f) / T_f (``auv.vehicle.thrusters``, as in the
    plant) under a command held over one control period Ts (zero-order hold), discretised
    exactly: with a = exp(-Ts / T_f),
        f(t_k + Ts) = a f_k + (1 - a) s,               s = sat(u_k)
        mean of f over the period = s + (f_k - s) (T_f / Ts) (1 - a).
    ``step(u)`` returns that mean (the force to hold over the period: its integral is exact)
    and moves the lag state on; T_f = 0 is no lag (the mean is s). The arithmetic is on Python
    floats, one thruster at a time (the same IEEE operations, in the same order, as the
    vector form: the results are bit for bit those of numpy on the arrays)."""

    def __init__(self, thrusters: ThrusterGeometry, period: float) -> None:
        if not period > 0:
            raise ValueError(f"control period must be > 0 s, got {period}")
        self.thrusters = thrusters
        T = float(thrusters.time_constant)
        self.a = math.exp(-period / T) if T > 0 else 0.0
        self.w = T / period * (1.0 - self.a) if T > 0 else 0.0
        self._lo, self._hi = float(thrusters.f_min), float(thrusters.f_max)
        self._f = np.zeros(thrusters.n)          # moved on in place (also by Actuation.actuate)

    @property
    def f(self) -> np.ndarray:
        """The lag state: the thruster forces at the end of the last period (N)."""
        return self._f.copy()

    @f.setter
    def f(self, value: np.ndarray) -> None:
        self._f = np.array(value, dtype=np.float64).reshape(-1)

    def step(self, u: np.ndarray) -> np.ndarray:
        """Thruster forces (mean over the coming period) for the command u held over it."""
        lo, hi, a, w = self._lo, self._hi, self.a, self.w
        mean, f = [], []
        for x, fk in zip(u.tolist(), self._f.tolist()):
            s = min(max(x, lo), hi)                 # np.clip: NaN stays NaN
            mean.append(s + (fk - s) * w)
            f.append(s + (fk - s) * a)
        self._f[:] = f
        return np.array(mean, dtype=float)


@dataclass(frozen=True)
class Actuation:
    """How a law's generalised force reaches the actuator."""

    thrusters: ThrusterGeometry
    ideal: bool                  # ideal 6-DOF actuator: the command is a generalised force
    allocate: Any | None         # allocation stage (None: ideal actuator, fully actuated law)

    def __post_init__(self) -> None:
        thr = self.thrusters                   # constants of the per-tick path
        object.__setattr__(self, "_sat", thr.saturate)
        object.__setattr__(self, "_B", thr.B_T)
        # thrusters with the priority allocation: a tick's actuation is one compiled call
        fused = None
        if not self.ideal and isinstance(self.allocate, PriorityAllocator):
            al = self.allocate
            fused = (*al.tables, al.f_min, al.f_max,
                     np.array(thr.B_T, dtype=np.float64))       # (B_T itself is read-only)
        object.__setattr__(self, "_fused", fused)

    def actuate(self, tau: np.ndarray, lag: ThrusterLag | None) -> tuple[np.ndarray, np.ndarray,
                                                                           np.ndarray, bool]:
        """A tick's (command u, force the law is told, force the observers are told, ok): ``command``
        (u zero when not all finite: ok False), then ``applied`` of u through ``lag``; in one
        compiled call for thrusters with the priority allocation (``autopilot.actuation_kernel``)."""
        fused = self._fused
        if fused is not None and lag is not None:
            return actuate(as_kernel_array(tau), *fused, lag._f, lag.a, lag.w)
        u, applied_model = self.command(tau)
        ok = math.isfinite(sum(u.tolist()))
        if not ok:
            u = self.zero()
            applied_model = np.zeros(6)
        return u, applied_model, self.applied(u, lag), ok

    def command(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(command sent, generalised force the thrusters can apply) for a law's tau.

        A law with an actuated subset is allocated to the thrusters even on the ideal actuator
        (which then receives B_T f), so it sees the same thruster limits in both cases."""
        if self.allocate is None:
            return tau, tau
        f = self.allocate(tau)
        B = self._B
        if self.ideal:
            return B @ f, B @ self._sat(f)
        return f, B @ self._sat(f)

    def applied(self, u: np.ndarray, lag: ThrusterLag | None = None) -> np.ndarray:
        """The generalised force the actuator applies for command u: saturation, and the
        thrusters' lag when ``lag`` is given (advanced one period); the ideal actuator: u."""
        if self.ideal:
            return u
        f = self._sat(u) if lag is None else lag.step(u)
        return self._B @ f

    def zero(self) -> np.ndarray:
        return np.zeros(6 if self.ideal else self.thrusters.n)


class Autopilot:
    def __init__(self, observer: Observer | None, guidance: Guidance, controller: SafeController,
                 actuation: Actuation, period: float, log: LogSink) -> None:
        self.observer = observer
        self.guidance = guidance
        self.ctrl = controller
        self.actuation = actuation
        self.period = float(period)
        self.log = log
        self._pending: list[SensorSample] = []
        self._tau_applied = np.zeros(6)
        self._lag = None if actuation.ideal else ThrusterLag(actuation.thrusters, self.period)
        self.estimate: Estimate | None = None
        self.n_ticks = 0
        self.reference: tuple = (None, None)      # (trajectory, desired) of the last tick
        self.last_output = None
        self.n_bad_command = 0
        self._theta_shape: tuple | None = None
        self._keys: dict[tuple[bool, bool, bool], tuple[str, ...]] = {}

    def feed(self, samples: Iterable[SensorSample]) -> None:
        self._pending.extend(samples)

    def _observe(self, t: float) -> Estimate:
        """The observer's update on the samples fed since the last tick."""
        pending = self._pending
        est = self.observer.update(t, canonical_order(pending) if len(pending) > 1 else pending,
                                   self._tau_applied)
        self._pending = []
        self.estimate = est
        return est

    def step(self, t: float, feedback: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """One control tick at time t: the command to hold until the next tick."""
        obs = self.observer
        eta = nu = None
        if obs is not None:
            est = self._observe(t)
            eta, nu = est.eta, est.nu
            accepted, rejected = fix_counts(obs)
        if feedback is not None:
            eta, nu = feedback
        if eta is None:
            raise ValueError("an autopilot without an observer needs state feedback")
        finite = math.isfinite(sum(eta.tolist()) + sum(nu.tolist()))
        ref, desired = self.guidance(t, eta) if finite else (None, None)
        if ref is None:
            ref = desired = self.guidance.trajectory(t)       # the law rejects the bad state
        out = self.ctrl.step(t, eta, nu, desired, self.period)
        self.reference, self.last_output = (ref, desired), out
        u, applied_model, tau_obs, ok = self.actuation.actuate(out.tau, self._lag)
        if not ok:
            self.n_bad_command += 1
        self.ctrl.applied(applied_model)
        self._tau_applied = tau_obs
        self.n_ticks += 1
        # the log row: the same columns on every row once a column has appeared
        th = out.extra.get("theta_hat")
        if th is not None:
            self._theta_shape = np.shape(th)
        elif self._theta_shape is not None:
            th = np.full(self._theta_shape, np.nan)
        pacing = getattr(self.guidance, "pacing", None)      # the bounded law's path clock
        values = (t, out.eta_d if out.eta_d is not None else ref.eta, ref.eta, out.tau, u, tau_obs,
                  out.H_s)
        if obs is not None:
            values = (est.eta, est.nu, accepted, rejected) + values
        if th is not None:
            values += (th,)
        if pacing is not None:
            values += (pacing.slip,)
        shape = (obs is not None, th is not None, pacing is not None)
        keys = self._keys.get(shape)
        if keys is None:
            keys = self._keys[shape] = row_keys(*shape)
        append_row = getattr(self.log, "append_row", None)
        if append_row is not None:
            append_row(keys, values)
        else:
            self.log.append(**dict(zip(keys, values)))
        return u

    def safe_command(self) -> np.ndarray:
        """Zero thrust (safe state); the observers are told the thrust decaying through the lag."""
        u = self.actuation.zero()
        self._tau_applied = self.actuation.applied(u, self._lag) if self._lag is not None else np.zeros(6)
        return u

    def idle(self, t: float) -> np.ndarray:
        """A tick with the thrusters idle (disarmed): the observer still takes the samples."""
        if self.observer is not None:
            self._observe(t)
        return self.safe_command()

    def counters(self) -> dict[str, int]:
        out = {"ticks": self.n_ticks, "controller_faults": self.ctrl.n_faults,
               "bad_commands": self.n_bad_command}
        out.update({f"controller.{k}": int(v) for k, v in self.ctrl.counters().items()})
        obs = self.observer
        if obs is not None:
            out.update(obs.counters())
        return out


def row_keys(observer: bool, theta: bool, pacing: bool) -> tuple[str, ...]:
    """The columns of the autopilot's log row, in their order."""
    return (("est_eta", "est_nu", "fixes_accepted", "fixes_rejected") if observer else ()) + \
        ("t", "eta_d", "ref_eta", "tau_cmd", "u_cmd", "tau_obs", "H_s") + \
        (("theta_hat",) if theta else ()) + (("path_slip",) if pacing else ())


def fix_counts(obs: Observer) -> tuple[int, int]:
    """(accepted, rejected) position fixes so far: the observer's ``accepted_fixes`` and
    ``rejected_fixes`` where it has both (the fused observer, the EKF, the Lyapunov observer:
    the fixes they take themselves, the values their ``counters()`` give), else from
    ``counters()`` (which builds a dict: the PCH observer, that takes no fixes)."""
    acc = getattr(obs, "accepted_fixes", None)
    rej = getattr(obs, "rejected_fixes", None)
    if acc is None or rej is None:
        c = obs.counters()
        return c.get("accepted_fixes", 0), c.get("rejected_fixes", 0)
    return acc, rej


class _Column:
    """One column of a ``MemoryLog``: rows of one type (and shape and dtype, for arrays) in a
    preallocated array that grows by blocks; anything else turns it into a list of rows,
    made an array at the end (so ``np.array`` decides, as it did for the whole column)."""

    __slots__ = ("kind", "shape", "dtype", "data", "n", "rows")

    def __init__(self, first: Any) -> None:
        self.kind = type(first)
        self.n = 0
        self.rows: list | None = None
        self.data: np.ndarray | None = None
        if self.kind is np.ndarray:
            self.shape, self.dtype = first.shape, first.dtype
        else:
            try:
                a = np.asarray(first)
            except (OverflowError, ValueError, TypeError):
                a = np.empty(1, dtype=object)
            self.shape, self.dtype = None, a.dtype
            if a.ndim:
                self.rows = []
        if self.dtype.kind not in "biuf":
            self.rows = []

    def extend(self, values: list) -> None:
        """Append rows (a block of them, in order)."""
        if self.rows is None:
            block = None
            if set(map(type, values)) == {self.kind}:
                try:
                    block = np.array(values)        # what np.array makes of these rows
                except (ValueError, OverflowError, TypeError):
                    pass
            if block is not None and block.dtype == self.dtype and block.shape[1:] == (self.shape or ()):
                n, m = self.n, len(values)
                if self.data is None or n + m > len(self.data):
                    self._grow(n + m)
                self.data[n:n + m] = block
                self.n = n + m
                return
            self.rows = [] if self.data is None else list(self.data[:self.n])
            self.data = None
        self.rows.extend(values)

    def _grow(self, need: int) -> None:
        cap = max(need, 2 * (0 if self.data is None else len(self.data)), MemoryLog.BLOCK)
        data = np.empty((cap,) + (self.shape or ()), self.dtype)
        if self.data is not None:
            data[:self.n] = self.data[:self.n]
        self.data = data

    def array(self) -> np.ndarray:
        return np.array(self.rows) if self.rows is not None else self.data[:self.n].copy()

    def __len__(self) -> int:
        return self.n if self.rows is None else len(self.rows)


class MemoryLog:
    """A log kept in memory (batch runs): a preallocated array per column, grown by blocks;
    ``arrays()`` gives each column as ``np.array`` of its rows (the same keys, dtypes, shapes
    and values as a dict of lists made arrays). Rows are taken with ``append(**row)`` (the
    ``LogSink`` protocol) or, without a dict, ``append_row(keys, values)``; a block of rows is
    held as tuples and written into the arrays column by column (one numpy call per column
    per block, not per row: numpy's cost is per call). The values are copied when their block
    is written: a row's arrays must not be changed in place before then (no stage does)."""

    BLOCK = 512               # rows held before they are written into the columns

    def __init__(self) -> None:
        self._cols: dict[str, _Column] = {}
        self._keys: tuple[str, ...] | None = None
        self._block: list[tuple] = []

    def append(self, **row: Any) -> None:
        keys = tuple(row)
        self.append_row(self._keys if keys == self._keys else keys, tuple(row.values()))

    def append_row(self, keys: tuple[str, ...], values: tuple) -> None:
        """One row: ``values[i]`` is column ``keys[i]`` (pass the same keys tuple every row:
        it is compared by identity)."""
        if keys is not self._keys:
            self._flush()
            self._keys = keys
        block = self._block
        block.append(values)
        if len(block) >= self.BLOCK:
            self._flush()

    def _flush(self) -> None:
        block, keys = self._block, self._keys
        if not block:
            return
        self._block = []
        cols = self._cols
        for k, values in zip(keys, zip(*block)):
            col = cols.get(k)
            if col is None:
                col = cols[k] = _Column(values[0])
            col.extend(values)

    def arrays(self) -> dict[str, np.ndarray]:
        self._flush()
        return {k: c.array() for k, c in self._cols.items() if len(c)}
