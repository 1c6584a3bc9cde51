"""What every controller shares: its output type and the finite-output guard.

A controller maps (t, estimated eta, nu, desired reference, dt) to a generalised force tau (6)
on the axes it actuates (``actuated``: axis indices, or None for a fully actuated law); the
allocation stage (``autopilot.allocation``) turns it into thruster forces, and the autopilot
tells the law the force actually applied (``applied``). ``SafeController`` wraps any
controller: a NaN/inf in the inputs or the output, or an exception inside the law, is
counted, reported and replaced by the safe output (zero force); it is never sent on.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from autopilot.guidance.trajectories import Reference


@dataclass
class ControlOutput:
    tau: np.ndarray                    # (6,) requested generalised force
    H_s: float = float("nan")          # shaped Hamiltonian (or the law's Lyapunov function)
    eta_d: np.ndarray | None = None    # desired pose actually used (LOS attitude for ch 5)
    extra: dict = field(default_factory=dict)


class Controller(Protocol):
    actuated: tuple[int, ...] | None

    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, ref: Reference,
             dt: float) -> ControlOutput: ...

    def applied(self, tau: np.ndarray) -> None:
        """The generalised force the actuators apply for the last output (after allocation
        and saturation)."""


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
        # a sum is finite only if every element is (cheaper than np.isfinite on each array)
        if not math.isfinite(float(eta.sum()) + float(nu.sum())):
            return self._safe("non-finite state input")
        if not math.isfinite(float(ref.eta.sum() + ref.eta_dot.sum() + ref.eta_ddot.sum())):
            return self._safe("non-finite reference")
        try:
            out = self.inner.step(t, eta, nu, ref, dt)
        except (FloatingPointError, ZeroDivisionError, np.linalg.LinAlgError, ValueError) as exc:
            return self._safe(f"{type(exc).__name__}: {exc}")
        if not math.isfinite(float(out.tau.sum())):
            return self._safe("non-finite controller output")
        return out

    def applied(self, tau: np.ndarray) -> None:
        self.inner.applied(tau)
