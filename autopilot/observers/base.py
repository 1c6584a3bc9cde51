"""What the observers share: the estimate they return and the sample bookkeeping."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Estimate:
    t: float
    eta: np.ndarray          # (6,) NED position and Euler angles
    nu: np.ndarray           # (6,) body velocities


class History:
    """A short, time-ordered record of a vector (e.g. a position estimate), for comparing a
    late measurement with the estimate at its own measurement time (latency compensation)."""

    def __init__(self, t0: float, x0: np.ndarray, span_s: float) -> None:
        self.span_s = float(span_s)
        self._t: list[float] = [float(t0)]
        self._x: list[np.ndarray] = [np.array(x0, dtype=float)]

    @property
    def oldest(self) -> float:
        return self._t[0]

    def append(self, t: float, x: np.ndarray) -> None:
        self._t.append(float(t))
        self._x.append(np.array(x, dtype=float))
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
            return self._x[-1]
        i = max(1, int(np.searchsorted(self._t, t)))
        t0, t1 = self._t[i - 1], self._t[i]
        w = 0.0 if t1 == t0 else (t - t0) / (t1 - t0)
        return self._x[i - 1] + w * (self._x[i] - self._x[i - 1])
