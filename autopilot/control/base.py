"""What every controller shares: its output type and the finite-output guard.

A controller maps (t, estimated eta, nu, desired reference, dt) to a generalised force tau (6)
on the axes it actuates (``actuated``: axis indices, or None for a fully actuated law); the
allocation stage (``autopilot.allocation``) turns it into thruster forces, and the autopilot
tells the law the force actually applied (``applied``). ``SafeController`` wraps any
controller: a NaN/inf in the inputs or the output, a state or reference not of shape (6,), or
an exception inside the law, is counted, reported and replaced by the safe output (zero
force); it is never sent on.
"""
from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from autopilot.guidance.trajectories import Reference


class ControlOutput:
    """One step's output (a plain class with slots: one is made per control tick). The arrays
    are the step's own: the autopilot keeps them in its log row, no law mutates them later."""

    __slots__ = ("tau", "H_s", "eta_d", "extra")

    def __init__(self, tau: np.ndarray, H_s: float = float("nan"), eta_d: np.ndarray | None = None,
                 extra: dict | None = None) -> None:
        self.tau = tau                 # (6,) requested generalised force
        self.H_s = H_s                 # shaped Hamiltonian (or the law's Lyapunov function)
        self.eta_d = eta_d             # desired pose actually used (LOS attitude for ch 5)
        self.extra = {} if extra is None else extra

    def __repr__(self) -> str:
        return f"ControlOutput(tau={self.tau!r}, H_s={self.H_s!r}, eta_d={self.eta_d!r}, extra={self.extra!r})"


class Controller(Protocol):
    actuated: tuple[int, ...] | None

    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, ref: Reference,
             dt: float) -> ControlOutput: ...

    def applied(self, tau: np.ndarray) -> None:
        """The generalised force the actuators apply for the last output (after allocation
        and saturation)."""

    # optional: counters() -> dict[str, int] (reported as "controller.<name>" with the
    # autopilot's counters) and reset() (called after a fault, to drop internal memory)


_SIX = (6,)


class SafeController:
    """Finite-output guard around a controller (counts and remembers faults)."""

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.actuated = inner.actuated
        self.n_faults = 0
        self.last_fault: str | None = None

    def _safe(self, reason: str) -> ControlOutput:
        self.n_faults += 1
        self.last_fault = reason
        reset = getattr(self.inner, "reset", None)
        if callable(reset):             # drop internal memory that may hold the bad values
            reset()
        return ControlOutput(tau=np.zeros(6), extra={"fault": reason})

    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, ref: Reference,
             dt: float) -> ControlOutput:
        # the laws' compiled kernels read 6 entries of each: any other shape is refused here
        if getattr(eta, "shape", None) != _SIX or getattr(nu, "shape", None) != _SIX:
            return self._safe("state of the wrong shape")
        if getattr(ref.eta, "shape", None) != _SIX or getattr(ref.eta_dot, "shape", None) != _SIX or \
                getattr(ref.eta_ddot, "shape", None) != _SIX:
            return self._safe("reference of the wrong shape")
        # a sum is finite only if every element is (cheaper than np.isfinite on each array)
        if not math.isfinite(sum(eta.tolist()) + sum(nu.tolist())):
            return self._safe("non-finite state input")
        if not math.isfinite(sum(ref.eta.tolist()) + sum(ref.eta_dot.tolist()) + sum(ref.eta_ddot.tolist())):
            return self._safe("non-finite reference")
        try:
            out = self.inner.step(t, eta, nu, ref, dt)
        except (FloatingPointError, ZeroDivisionError, OverflowError, np.linalg.LinAlgError, ValueError) as exc:
            return self._safe(f"{type(exc).__name__}: {exc}")
        if getattr(out.tau, "shape", None) != _SIX:        # the allocation reads 6 entries
            return self._safe("controller output of the wrong shape")
        if not math.isfinite(sum(out.tau.tolist())):
            return self._safe("non-finite controller output")
        return out

    def applied(self, tau: np.ndarray) -> None:
        self.inner.applied(tau)

    def counters(self) -> dict[str, int]:
        """The law's own counters (its optional ``counters()``), e.g. steps it saturated."""
        c = getattr(self.inner, "counters", None)
        return dict(c()) if callable(c) else {}
