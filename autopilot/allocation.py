"""Thruster allocation, the one place where a generalised force becomes thruster forces.

Chosen by what the law actuates and by the actuator (``autopilot.factory``):
- ``PriorityAllocator``: laws with an actuated subset (underactuated PCH, backstepping). Rows
  the thrusters reach but the law does not actuate are commanded to zero, and attitude
  moments have priority over the translational request when the thrusters saturate.
- ``PseudoInverse``: fully actuated laws (chapter 4 PCH) on thrusters; least squares.
- none: a fully actuated law on the ideal 6-DOF actuator gets its tau as the command.
"""
from __future__ import annotations

import numpy as np

from auv.jit import as_kernel_array
from auv.vehicle.thrusters import ThrusterGeometry

from .actuation_kernel import priority_forces


class PriorityAllocator:
    """Thruster forces for a generalised force on the actuated axes, saturation-aware.

    Rows the thrusters reach but the controller does not actuate (heave in the 3-DOF case)
    are commanded to zero; least squares (pseudo-inverse) over the reachable rows. Attitude
    moments have priority: when the request does not fit in the thruster limits, the
    translational part (surge, heave) is scaled down by the largest factor s in [0, 1] that
    fits, so a large position error cannot use up the tail thrusters' differential (yaw).
    """

    def __init__(self, thrusters: ThrusterGeometry, actuated_idx: list[int]) -> None:
        B = thrusters.B_T
        self.rows = [i for i in range(6) if np.any(np.abs(B[i]) > 1e-12)]
        missing = [i for i in actuated_idx if i not in self.rows]
        if missing:
            raise ValueError(f"thrusters cannot act on axes {missing}")
        self.actuated = list(actuated_idx)
        self.pinv = np.linalg.pinv(B[self.rows])
        self.f_min, self.f_max = float(thrusters.f_min), float(thrusters.f_max)
        self._lo = np.array([1.0 if (i in self.actuated and i < 3) else 0.0 for i in self.rows])
        self._hi = np.array([1.0 if (i in self.actuated and i >= 3) else 0.0 for i in self.rows])
        # per thruster, the pseudo-inverse's non-zero (axis, weight) pairs of the attitude and
        # of the translational rows, in row order, as padded tables for the compiled kernel
        P = self.pinv
        hi = [[(r, float(P[k, c])) for c, r in enumerate(self.rows) if self._hi[c] and P[k, c] != 0.0]
              for k in range(P.shape[0])]
        lo = [[(r, float(P[k, c])) for c, r in enumerate(self.rows) if self._lo[c] and P[k, c] != 0.0]
              for k in range(P.shape[0])]
        self.tables = _tables(hi) + _tables(lo)

    def __call__(self, tau: np.ndarray) -> np.ndarray:
        """Thruster forces (n_thr,) for the requested generalised force (6,)."""
        return priority_forces(as_kernel_array(tau), *self.tables, self.f_min, self.f_max)


def _tables(pairs: list[list[tuple[int, float]]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, weights, counts) of per-thruster (axis, weight) lists, padded to the longest."""
    m = max(1, max(len(p) for p in pairs))
    rows, weights = np.zeros((len(pairs), m), dtype=np.int64), np.zeros((len(pairs), m))
    for k, p in enumerate(pairs):
        for j, (r, wt) in enumerate(p):
            rows[k, j], weights[k, j] = r, wt
    return rows, weights, np.array([len(p) for p in pairs], dtype=np.int64)


class PseudoInverse:
    """Least-squares thruster forces (components outside the range of B_T are ignored)."""

    def __init__(self, thrusters: ThrusterGeometry) -> None:
        self.thrusters = thrusters

    def __call__(self, tau: np.ndarray) -> np.ndarray:
        return self.thrusters.allocate(tau)
