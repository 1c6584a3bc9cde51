"""What every controller shares: its output type and the finite-output guard.

A controller maps (t, estimated eta, nu, reference, dt) to a generalised force tau (6) and,
when it allocates, thruster forces. ``SafeController`` wraps any controller: a NaN/inf in the
inputs or the output, or an exception inside the law, is counted, reported and replaced by
the safe output (zero thrust); it is never sent on.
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
    thrust: np.ndarray | None = None   # (n_thr,) thruster forces when the controller allocates
    H_s: float = float("nan")          # shaped Hamiltonian (or the law's Lyapunov function)
    eta_d: np.ndarray | None = None    # desired pose actually used (LOS attitude for ch 5)
    extra: dict = field(default_factory=dict)


class Controller(Protocol):
    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, ref: Reference,
             dt: float) -> ControlOutput: ...


class SafeController:
    """Finite-output guard around a controller (counts and remembers faults)."""

    def __init__(self, inner: Controller, n_thrusters: int) -> None:
        self.inner = inner
        self.n_thrusters = n_thrusters
        self.n_faults = 0
        self.last_fault: str | None = None

    def _safe(self, reason: str) -> ControlOutput:
        self.n_faults += 1
        self.last_fault = reason
        reset = getattr(self.inner, "reset", None)
        if callable(reset):             # drop internal memory that may hold the bad values
            reset()
        return ControlOutput(tau=np.zeros(6), thrust=np.zeros(self.n_thrusters),
                             extra={"fault": reason})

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
        total = float(out.tau.sum()) + (0.0 if out.thrust is None else float(out.thrust.sum()))
        if not math.isfinite(total):
            return self._safe("non-finite controller output")
        return out
