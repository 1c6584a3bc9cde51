"""The model terms a control law needs once per step, on Python floats.

A control step works on 6-vectors; a numpy call on one costs more than the arithmetic (1-3 us
each on the 2-core machine), so the laws unpacked eta, nu and the reference into floats once
and used these. The laws' steps are now compiled kernels (``*_kernel.py``, with the same sums in
``autopilot/kernel_terms.py``, replayed against this code's recorded outputs); only the
bounded law still takes its constants (W - B, r_W) from ``ScalarModel``. They are the equations of ``auv/vehicle/kinematics.py`` (J1, J2, J^-1, d/dt J^-1,
eqs 2.3-2.5) and ``auv/vehicle/dynamics.py`` (g of eq 5.5, C(nu) of eq 2.11, D(nu) of eq 2.32),
written term for term in the same order, so an element computed there elementwise has the
same value here. Sums of products (the matrix-vector products numpy hands to BLAS, which
fuses multiply-adds) run left to right without fusing: they can differ from the numpy form in
the last bit (tests/test_control_speed.py measures it).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from auv.vehicle.model import VehicleModel

cos, sin, tan, atan2 = math.cos, math.sin, math.tan, math.atan2


def wrap(a: float) -> float:
    """Angle wrapped to (-pi, pi], as ``auv.vehicle.kinematics.wrap_angle``."""
    return atan2(sin(a), cos(a))


def _straight_line(name: str, args: str, rows: list[list[str]]) -> Callable:
    """A function returning one sum per row, generated once as straight-line code (a loop
    over a matrix's entries costs more in Python than the arithmetic)."""
    body = ", ".join(" + ".join(terms) if terms else "0.0" for terms in rows)
    src = f"def {name}({args}):\n    return [{body}]\n"
    ns: dict = {}
    exec(compile(src, f"<{name}>", "exec"), {"abs": abs}, ns)
    return ns[name]


def matvec_code(A: np.ndarray, name: str = "matvec") -> Callable[[list], list]:
    """x -> A x over the non-zero entries of a constant A, each sum left to right."""
    rows = [[f"{float(A[i, j])!r} * x[{j}]" for j in range(A.shape[1]) if A[i, j] != 0.0]
            for i in range(A.shape[0])]
    return _straight_line(name, "x", rows)


def damping_code(D_derivs: np.ndarray) -> Callable[[list, list], list]:
    """(nu, x) -> D(nu) x of eq 2.32, D_ij = -(derivative)_ij |nu_j|."""
    rows = [[f"{-float(D_derivs[i, j])!r} * abs(nu[{j}]) * x[{j}]" for j in range(6) if D_derivs[i, j] != 0.0]
            for i in range(6)]
    return _straight_line("D_times", "nu, x", rows)


class ScalarModel:
    """g(eta), M x, x^T M x, C(nu) x and D(nu) x of one VehicleModel, on floats."""

    def __init__(self, model: VehicleModel) -> None:
        self.WB = float(model.WB)
        self.xw, self.yw, self.zw = (float(v) for v in model.rW)
        self.M_times = matvec_code(model.M, "M_times")           # M x (as dynamics.matvec)
        self._xTM = matvec_code(model.M.T, "xT_M")                # (x^T M)^T
        self.D_times = damping_code(model.params.D_derivs)

    def g(self, cf: float, sf: float, ct: float, st: float) -> tuple:
        """Restoring vector g(eta), eq 5.5 (as VehicleModel.g and dynamics.restoring)."""
        WB, xw, yw, zw = self.WB, self.xw, self.yw, self.zw
        ctsf, ctcf = ct * sf, ct * cf
        return (WB * st, -WB * ctsf, -WB * ctcf, -yw * ctcf + zw * ctsf, zw * st + xw * ctcf,
                -xw * ctsf - yw * st)

    def xMx(self, x: list) -> float:
        """x^T M x, formed as (x^T M) x."""
        w0, w1, w2, w3, w4, w5 = self._xTM(x)
        return w0 * x[0] + w1 * x[1] + w2 * x[2] + w3 * x[3] + w4 * x[4] + w5 * x[5]

    def C_times(self, nu: list, x: list) -> list:
        """C(nu) x of eq 2.11: C = [[0, -S(a)], [-S(a), -S(b)]], [a; b] = M nu."""
        a0, a1, a2, b0, b1, b2 = self.M_times(nu)
        x0, x1, x2, x3, x4, x5 = x
        return [a2 * x4 - a1 * x5, -a2 * x3 + a0 * x5, a1 * x3 - a0 * x4,
                a2 * x1 - a1 * x2 + b2 * x4 - b1 * x5,
                -a2 * x0 + a0 * x2 - b2 * x3 + b0 * x5,
                a1 * x0 - a0 * x1 + b1 * x3 - b0 * x4]
