"""Model terms the compiled laws share (``underactuated_kernel``, ``pch_kernel``), on float64 arrays:
the sums of ``_scalar``'s generated straight-line code, over a constant matrix's non-zero
entries, left to right from the first term (so they are that code's values bit for bit).
A 6 x 6 matrix is passed as 36 row-major entries of the constants array c from offset o."""
from __future__ import annotations

from numba import njit


@njit(cache=True, error_model="numpy")
def matvec(c, o, x, out):
    """out = A x (``_scalar.matvec_code``): M x with A = M, eq 2.11's [a; b] = M nu."""
    for i in range(6):
        acc = 0.0
        first = True
        for j in range(6):
            m = c[o + 6 * i + j]
            if m != 0.0:
                if first:
                    acc = m * x[j]
                    first = False
                else:
                    acc = acc + m * x[j]
        out[i] = acc


@njit(cache=True, error_model="numpy")
def damping(c, o, nu, x, out):
    """out = D(nu) x of eq 2.32 (``_scalar.damping_code``) with c[o:o+36] = -D derivatives:
    D_ij = -(derivative)_ij |nu_j|."""
    for i in range(6):
        acc = 0.0
        first = True
        for j in range(6):
            m = c[o + 6 * i + j]
            if m != 0.0:
                if first:
                    acc = m * abs(nu[j]) * x[j]
                    first = False
                else:
                    acc = acc + m * abs(nu[j]) * x[j]
        out[i] = acc


@njit(cache=True, error_model="numpy")
def xMx(c, o, x):
    """x^T M x formed as (x^T M) x (``ScalarModel.xMx``), M = c[o:o+36]."""
    s = 0.0
    for j in range(6):
        acc = 0.0
        first = True
        for i in range(6):
            m = c[o + 6 * i + j]
            if m != 0.0:
                if first:
                    acc = m * x[i]
                    first = False
                else:
                    acc = acc + m * x[i]
        if j == 0:
            s = acc * x[0]
        else:
            s = s + acc * x[j]
    return s
