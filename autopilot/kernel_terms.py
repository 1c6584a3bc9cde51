"""Model terms the compiled laws share (``autopilot/control/*_kernel.py``), on floats and
float64 arrays, each the expression of the scalar Python code the kernels replaced, so their
values are that code's bit for bit:
- ``J1_rows`` (eq 2.3, as ``auv.vehicle.kinematics.J1_rows``), ``wrap`` (an angle to
  (-pi, pi]), ``restoring`` (g of eq 5.5, as ``VehicleModel.g``);
- matrix-vector sums over a constant matrix's non-zero entries, left to right from the first
  term, as that code's generated straight-line sums ran: ``sparse_dot``, ``matvec``,
  ``damping``, ``xMx``. A 6 x 6 matrix is passed as 36 row-major entries of the constants
  array c from offset o."""
from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def J1_rows(cf, sf, ct, st, cp, sp):
    """J1(eta2) of eq 2.3 (body -> NED), row-major, from the angles' cos / sin."""
    return (cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st,
            sp * ct, cp * cf + sf * st * sp, -cp * sf + sp * cf * st,
            -st, ct * sf, cf * ct)


@njit(cache=True, error_model="numpy")
def wrap(a):
    """a wrapped to (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


@njit(cache=True, error_model="numpy")
def restoring(WB, xw, yw, zw, cf, sf, ct, st):
    """g(eta) of eq 5.5 (W - B, r_W; the angles' cos / sin)."""
    ctsf, ctcf = ct * sf, ct * cf
    return (WB * st, -WB * ctsf, -WB * ctcf, -yw * ctcf + zw * ctsf, zw * st + xw * ctcf,
            -xw * ctsf - yw * st)


@njit(cache=True, error_model="numpy")
def sparse_dot(c, start, step, x):
    """sum_k c[start + k step] x[k] (k = 0..5) over the non-zero c entries, left to right from
    the first: one row (step 1) or column (step 6) of a matrix in c times x, as the generated
    code summed it."""
    acc = 0.0
    first = True
    for k in range(6):
        m = c[start + k * step]
        if m != 0.0:
            if first:
                acc = m * x[k]
                first = False
            else:
                acc = acc + m * x[k]
    return acc


@njit(cache=True, error_model="numpy")
def matvec(c, o, x, out):
    """out = A x, A = c[o:o+36]: M x, eq 2.11's [a; b] = M nu."""
    for i in range(6):
        out[i] = sparse_dot(c, o + 6 * i, 1, x)


@njit(cache=True, error_model="numpy")
def damping(c, o, nu, x, out):
    """out = D(nu) x of eq 2.32 with c[o:o+36] = -D derivatives: D_ij = -(derivative)_ij |nu_j|."""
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
    """x^T M x formed as (x^T M) x, M = c[o:o+36]."""
    s = sparse_dot(c, o, 6, x) * x[0]
    for j in range(1, 6):
        s = s + sparse_dot(c, o + j, 6, x) * x[j]
    return s


# name -> dispatcher of every term, for ``auv.jit.BackgroundKernel``'s interpreted kernel
TERMS = {"J1_rows": J1_rows, "wrap": wrap, "restoring": restoring, "sparse_dot": sparse_dot,
         "matvec": matvec, "damping": damping, "xMx": xMx}
