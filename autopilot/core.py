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

from autopilot.control.base import SafeController
from autopilot.guidance.guidance import Guidance
from autopilot.observers.base import Estimate, Observer
from vehicle.messages import SensorSample
from vehicle.thrusters import ThrusterGeometry

_RANK = {"ins": 0, "depth": 1, "beacon": 2, "gnss": 3, "power": 4}   # power: the observers ignore it


def canonical_order(samples: list[SensorSample]) -> list[SensorSample]:
    """Samples sorted by (t_meas, sensor, seq): the same order in-process and over a bus."""
    return sorted(samples, key=lambda s: (s.t_meas, _RANK.get(s.kind, 9), s.seq))


class LogSink(Protocol):
    def append(self, **row: Any) -> None: ...




class ThrusterLag:
    """The thrusters' first-order lag f' = (sat(u) - f) / T_f (``vehicle.thrusters``, as in the
    plant) under a command held over one control period Ts (zero-order hold), discretised
    exactly: with a = exp(-Ts / T_f),
        f(t_k + Ts) = a f_k + (1 - a) s,               s = sat(u_k)
        mean of f over the period = s + (f_k - s) (T_f / Ts) (1 - a).
    ``step(u)`` returns that mean (the force to hold over the period: its integral is exact)
    and moves the lag state on; T_f = 0 is no lag (the mean is s)."""

    def __init__(self, thrusters: ThrusterGeometry, period: float) -> None:
        if not period > 0:
            raise ValueError(f"control period must be > 0 s, got {period}")
        self.thrusters = thrusters
        T = float(thrusters.time_constant)
        self.a = math.exp(-period / T) if T > 0 else 0.0
        self.w = T / period * (1.0 - self.a) if T > 0 else 0.0
        self.f = np.zeros(thrusters.n)

    def step(self, u: np.ndarray) -> np.ndarray:
        """Thruster forces (mean over the coming period) for the command u held over it."""
        s = self.thrusters.saturate(u)
        mean = s + (self.f - s) * self.w
        self.f = s + (self.f - s) * self.a
        return mean


@dataclass(frozen=True)
class Actuation:
    """How a law's generalised force reaches the actuator."""

    thrusters: ThrusterGeometry
    ideal: bool                  # ideal 6-DOF actuator: the command is a generalised force
    allocate: Any | None         # allocation stage (None: ideal actuator, fully actuated law)

    def command(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(command sent, generalised force the thrusters can apply) for a law's tau.

        A law with an actuated subset is allocated to the thrusters even on the ideal actuator
        (which then receives B_T f), so it sees the same thruster limits in both cases."""
        thr = self.thrusters
        if self.allocate is None:
            return tau, tau
        f = self.allocate(tau)
        if self.ideal:
            return thr.B_T @ f, thr.B_T @ thr.saturate(f)
        return f, thr.B_T @ thr.saturate(f)

    def applied(self, u: np.ndarray, lag: ThrusterLag | None = None) -> np.ndarray:
        """The generalised force the actuator applies for command u: saturation, and the
        thrusters' lag when ``lag`` is given (advanced one period); the ideal actuator: u."""
        if self.ideal:
            return u
        f = self.thrusters.saturate(u) if lag is None else lag.step(u)
        return self.thrusters.B_T @ f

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

    def feed(self, samples: Iterable[SensorSample]) -> None:
        self._pending.extend(samples)

    def step(self, t: float, feedback: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """One control tick at time t: the command to hold until the next tick."""
        rec: dict[str, Any] = {}
        eta = nu = None
        if self.observer is not None:
            samples = canonical_order(self._pending) if len(self._pending) > 1 else self._pending
            est = self.observer.update(t, samples, self._tau_applied)
            self._pending = []
            self.estimate = est
            rec["est_eta"], rec["est_nu"] = est.eta, est.nu
            c = self.observer.counters()           # cumulative: a fix taken / gated at this tick
            rec["fixes_accepted"] = c.get("accepted_fixes", 0)
            rec["fixes_rejected"] = c.get("rejected_fixes", 0)
            eta, nu = est.eta, est.nu
        if feedback is not None:
            eta, nu = feedback
        if eta is None:
            raise ValueError("an autopilot without an observer needs state feedback")
        finite = math.isfinite(float(eta.sum()) + float(nu.sum()))
        ref, desired = self.guidance(t, eta) if finite else (None, None)
        if ref is None:
            ref = desired = self.guidance.trajectory(t)       # the law rejects the bad state
        out = self.ctrl.step(t, eta, nu, desired, self.period)
        self.reference, self.last_output = (ref, desired), out
        u, applied_model = self.actuation.command(out.tau)
        if not math.isfinite(float(u.sum())):
            self.n_bad_command += 1
            u = self.actuation.zero()
            applied_model = np.zeros(6)
        self.ctrl.applied(applied_model)
        self._tau_applied = self.actuation.applied(u, self._lag)
        self.n_ticks += 1
        rec.update(t=t, eta_d=out.eta_d if out.eta_d is not None else ref.eta, ref_eta=ref.eta,
                   tau_cmd=out.tau, u_cmd=u, tau_obs=self._tau_applied, H_s=out.H_s)
        th = out.extra.get("theta_hat")
        if th is not None or self._theta_shape is not None:    # same columns on every row
            if th is not None:
                self._theta_shape = np.shape(th)
            rec["theta_hat"] = th if th is not None else np.full(self._theta_shape, np.nan)
        pacing = getattr(self.guidance, "pacing", None)
        if pacing is not None:                               # the bounded law's path clock
            rec["path_slip"] = pacing.slip
        self.log.append(**rec)
        return u

    def safe_command(self) -> np.ndarray:
        """Zero thrust (safe state); the observers are told the thrust decaying through the lag."""
        u = self.actuation.zero()
        self._tau_applied = self.actuation.applied(u, self._lag) if self._lag is not None else np.zeros(6)
        return u

    def idle(self, t: float) -> np.ndarray:
        """A tick with the thrusters idle (disarmed): the observer still takes the samples."""
        if self.observer is not None:
            samples = canonical_order(self._pending) if len(self._pending) > 1 else self._pending
            self.estimate = self.observer.update(t, samples, self._tau_applied)
            self._pending = []
        return self.safe_command()

    def counters(self) -> dict[str, int]:
        out = {"ticks": self.n_ticks, "controller_faults": self.ctrl.n_faults,
               "bad_commands": self.n_bad_command}
        obs = self.observer
        if obs is not None:
            out.update(obs.counters())
        return out


class MemoryLog:
    """A log kept in memory (batch runs): lists of rows, arrays at the end."""

    def __init__(self) -> None:
        self._cols: dict[str, list] = {}

    def append(self, **row: Any) -> None:
        for k, v in row.items():
            self._cols.setdefault(k, []).append(v)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.array(v) for k, v in self._cols.items() if v}
