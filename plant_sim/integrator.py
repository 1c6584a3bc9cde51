"""Fixed-step RK4 of the plant state: one compiled kernel per plant step.

State layout x = [p_n (3, m, NED), q (4, unit quaternion body->NED), nu (6, body), f (n_thr, N)].
The attitude is a quaternion, so the plant never meets the Euler singularity at theta = +-90deg.
Inputs are held constant over a step (zero-order hold); the bias b and the current are too.

The sea surface is at z = 0. While the hull is fully submerged (z >= d/2, d the hull diameter)
the derivative is eq 2.15 exactly as it always was (one comparison more per evaluation); above
that, buoyancy, added mass, damping and the current's bias fade with the immersed fraction of
the hull and a wave-making heave damping acts at the waterline
(``auv.vehicle.dynamics.surface_body_accel``), so the vehicle breaches, falls back and floats.

Speed and compile time. ``_plant_step`` is the whole plant step in one call from Python: RK4
of ``_deriv`` (eq 2.2 with the quaternion kinematics, eq 2.15 or its surface form, the thruster
lag), the Euler angles and the actuator force of the new state (for ``Plant.state``), the
ocean-current bias step of eq 2.16 (``auv.vehicle.processes.GaussMarkov``, with the unit normals
that process drew) and the battery's load power (``auv.vehicle.battery``). These are the only two
compiled functions of the plant, written as scalar loops over the packed parameters into one
scratch array: no slicing, array expressions, np.zeros or calls into other kernels (numba's
compile time grows with every typed operation and every call site; a cold cache compiles the
two in about a third of the time the old tree of small kernels took, see
benchmarks/bench_plant.py). They repeat, operation for operation, the arithmetic of the
``auv.vehicle.dynamics`` / ``auv.vehicle.kinematics`` functions named in the comments (same operands,
same order, no fast-math), so the results are those functions' bit for bit
(tests/test_surface.py, tests/test_plant_speed.py). ``plant_step``, ``plant_deriv``,
``rk4_step`` and ``applied_tau`` keep their signatures for callers that integrate a bare state.

The constant parameters travel as one packed float array ``P`` (see ``pack_params``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from auv.vehicle.dynamics import RHO_AIR_OVER_WATER, wave_heave_damping
from auv.vehicle.model import VehicleModel

from auv.jit import BackgroundKernel

# P layout: M_inv(36) M_RB(36) M_A(36) D_derivs(36) WB(1) rW(3) ideal(1) f_min f_max T_lag(3) n_thr(1)
#           surface: d(1) W(1) B(1) r_g W(3) r_b B(3) rho_air/rho_water(1) d_w0(1), then B_T(6*n),
#           then the battery: has_battery(1) hotel(1) 1/f_max(1) 1/|f_min|(1) P_max(n)
_SURF = 36 * 4 + 1 + 3 + 1 + 3 + 1
_HDR = _SURF + 11

# plant_step's output row: x_new (nx) | euler (3) | tau (6) | b_new (n_b) | status | load power
STATUS_OK, STATUS_BAD_COMMAND, STATUS_DIVERGED = 0.0, 1.0, 2.0


def pack_params(model: VehicleModel, ideal: bool, battery=None) -> np.ndarray:
    """The packed parameters of ``plant_deriv`` / ``plant_step``; ``battery`` (a
    ``auv.vehicle.battery.Battery`` or None) adds its load coefficients (same floats it uses)."""
    p = model.params
    thr = p.thrusters
    B_T = np.zeros((6, 0)) if ideal else thr.B_T
    n = B_T.shape[1]
    if battery is None:
        bat = np.zeros(4 + n)
    else:
        bat = np.array([1.0, battery._hotel, battery._inv_fwd, battery._inv_rev, *battery._pmax])
    return np.concatenate([
        model.M_inv.ravel(), model.M_RB.ravel(), model.M_A.ravel(), p.D_derivs.ravel(),
        [model.WB], model.rW, [1.0 if ideal else 0.0], [thr.f_min, thr.f_max, thr.time_constant],
        [float(n)],
        [p.hull_diameter, p.W, p.B], p.r_g * p.W, p.r_b * p.B, [RHO_AIR_OVER_WATER],
        [wave_heave_damping(p.B, p.hull_diameter, model.M_RB[2, 2] + 0.5 * model.M_A[2, 2])],
        B_T.ravel(), bat,
    ])


# work array of _deriv (offsets): R (9, row major), nu_c (3), J^T b (6), tau (6), nu_r (6),
# nu_c_dot (6), g (6), C_RB nu (6), C_A nu_r (6), D(nu_r) nu_r (6), M_A nu_c_dot (6), D(nu) nu (6),
# M nu scratch (6), rhs (6), M_RB + f M_A (36), thrust used (n_thr)
_R, _NUC, _TB, _TAU, _NUR, _ND, _G, _CRB, _CA, _DR, _MA, _DN, _MN, _RHS, _A, _F = (
    0, 9, 12, 18, 24, 30, 36, 42, 48, 54, 60, 66, 72, 78, 84, 120)


@njit(cache=True)
def _deriv(x, u, b, V_c, P, w, dx):
    """x_dot into dx: eq 2.2 and the quaternion kinematics, eq 2.15 (relative-velocity form,
    bias J^T b) below the surface band or its surface form inside it, and the thruster lag.
    ``w`` is scratch (offsets _R .. _F). Each block is the vehicle.dynamics /
    vehicle.kinematics function named in its comment, with the same operations in the same
    order (the module doc says why it is written out)."""
    n = x.shape[0] - 13
    s = 0.0                                                # q / |q|: np.sum(q ** 2)
    for i in range(3, 7):
        s += x[i] * x[i]
    nq = math.sqrt(s)
    q0, q1, q2, q3 = x[3] / nq, x[4] / nq, x[5] / nq, x[6] / nq
    w[0] = 1 - 2 * (q2 * q2 + q3 * q3)                     # quat_to_R
    w[1] = 2 * (q1 * q2 - q0 * q3)
    w[2] = 2 * (q1 * q3 + q0 * q2)
    w[3] = 2 * (q1 * q2 + q0 * q3)
    w[4] = 1 - 2 * (q1 * q1 + q3 * q3)
    w[5] = 2 * (q2 * q3 - q0 * q1)
    w[6] = 2 * (q1 * q3 - q0 * q2)
    w[7] = 2 * (q2 * q3 + q0 * q1)
    w[8] = 1 - 2 * (q1 * q1 + q2 * q2)
    for i in range(3):                                     # matvec: R nu1 (eq 2.2), R^T V_c, R^T b1
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for j in range(3):
            a1 += w[3 * i + j] * x[7 + j]
            a2 += w[3 * j + i] * V_c[j]
            a3 += w[3 * j + i] * b[j]
        dx[i] = a1
        w[_NUC + i] = a2
        w[_TB + i] = a3
    p, r_q, r = x[10], x[11], x[12]                        # quat_dot
    dx[3] = 0.5 * (-q1 * p - q2 * r_q - q3 * r)
    dx[4] = 0.5 * (q0 * p - q3 * r_q + q2 * r)
    dx[5] = 0.5 * (q3 * p + q0 * r_q - q1 * r)
    dx[6] = 0.5 * (-q2 * p + q1 * r_q + q0 * r)
    if P[148] != 0.0:                                      # applied_tau: ideal, tau = u
        for i in range(6):
            w[_TAU + i] = u[i]
    else:                                                  # thrusters: tau = B_T f
        lag = P[151] > 0.0
        for j in range(n):
            v = u[j] if u[j] >= P[149] else P[149]         # _sat (np.maximum, np.minimum)
            v = v if v <= P[150] else P[150]
            if lag:                                        # first-order thruster lag
                dx[13 + j] = (v - x[13 + j]) / P[151]
                v = x[13 + j]
            w[_F + j] = v
        for i in range(6):
            acc = 0.0
            for j in range(n):
                acc += P[_HDR + i * n + j] * w[_F + j]
            w[_TAU + i] = acc
    rot_bias = b[3] != 0.0 or b[4] != 0.0 or b[5] != 0.0
    if rot_bias:                                           # matvec(J2(quat_to_euler(q)).T, b2)
        sth = 2 * (q0 * q2 - q1 * q3)
        sth = sth if sth < 1.0 else 1.0                    # max(-1.0, min(1.0, s))
        sth = sth if sth > -1.0 else -1.0
        phi = math.atan2(2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2))
        theta = math.asin(sth)
        cf, sf = math.cos(phi), math.sin(phi)
        ct, tt = math.cos(theta), math.tan(theta)
        b3, b4, b5 = b[3], b[4], b[5]
        w[_TB + 3] = 0.0 + 1.0 * b3 + 0.0 * b4 + 0.0 * b5
        w[_TB + 4] = 0.0 + sf * tt * b3 + cf * b4 + sf / ct * b5
        w[_TB + 5] = 0.0 + cf * tt * b3 + -sf * b4 + cf / ct * b5
    else:
        for i in range(3, 6):
            w[_TB + i] = 0.0
    for i in range(6):                                     # relative_velocity
        w[_NUR + i] = x[7 + i] - w[_NUC + i] if i < 3 else x[7 + i]
        w[_ND + i] = 0.0
    w[_ND] = -(r_q * w[_NUC + 2] - r * w[_NUC + 1])
    w[_ND + 1] = -(r * w[_NUC] - p * w[_NUC + 2])
    w[_ND + 2] = -(p * w[_NUC + 1] - r_q * w[_NUC])
    surface = x[2] < 0.5 * P[_SURF]                        # hull at or above the surface (not NaN)
    fi = 1.0
    d_w = 0.0
    WB, xw, yw, zw = P[144], P[145], P[146], P[147]
    if surface:                                            # immersed_fraction, waterline_breadth_sq
        d = P[_SURF]
        hh = x[2] + 0.5 * d
        fi = 0.0 if hh <= 0.0 else 1.0
        if 0.0 < hh < d:
            th = 2.0 * math.acos(1.0 - 2.0 * hh / d)
            fi = (th - math.sin(th)) / (2.0 * np.pi)
            d_w = P[_SURF + 10] * (4.0 * hh * (d - hh) / (d * d))
        WB = P[_SURF + 1] - fi * P[_SURF + 2]              # W - f B, r_g W - f r_b B
        xw = P[_SURF + 3] - fi * P[_SURF + 6]
        yw = P[_SURF + 4] - fi * P[_SURF + 7]
        zw = P[_SURF + 5] - fi * P[_SURF + 8]
    st, ctsf, ctcf = -w[6], w[7], w[8]                     # restoring (eq 5.5), r3 = R[2]
    w[_G] = WB * st
    w[_G + 1] = -WB * ctsf
    w[_G + 2] = -WB * ctcf
    w[_G + 3] = -yw * ctcf + zw * ctsf
    w[_G + 4] = zw * st + xw * ctcf
    w[_G + 5] = -xw * ctsf - yw * st
    for kk in range(2):                                     # coriolis_times_nu(M_RB, nu), (M_A, nu_r)
        v = x if kk == 0 else w
        vo = 7 if kk == 0 else _NUR
        mo = 36 if kk == 0 else 72
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += P[mo + 6 * i + j] * v[vo + j]
            w[_MN + i] = acc
        a0, a1, a2 = w[_MN], w[_MN + 1], w[_MN + 2]
        b0, b1, b2 = w[_MN + 3], w[_MN + 4], w[_MN + 5]
        uu, vv, ww = v[vo], v[vo + 1], v[vo + 2]
        pp, qq, rr = v[vo + 3], v[vo + 4], v[vo + 5]
        o = _CRB if kk == 0 else _CA
        w[o] = qq * a2 - rr * a1
        w[o + 1] = rr * a0 - pp * a2
        w[o + 2] = pp * a1 - qq * a0
        w[o + 3] = vv * a2 - ww * a1 + qq * b2 - rr * b1
        w[o + 4] = ww * a0 - uu * a2 + rr * b0 - pp * b2
        w[o + 5] = uu * a1 - vv * a0 + pp * b1 - qq * b0
    for i in range(6):                                     # damping_times_nu(D, nu_r), (D, nu);
        a1 = 0.0                                           # matvec(M_A, nu_c_dot)
        a2 = 0.0
        a3 = 0.0
        for j in range(6):
            dij = P[108 + 6 * i + j]
            a1 -= dij * abs(w[_NUR + j]) * w[_NUR + j]
            a2 += P[72 + 6 * i + j] * w[_ND + j]
            a3 -= dij * abs(x[7 + j]) * x[7 + j]
        w[_DR + i] = a1
        w[_MA + i] = a2
        w[_DN + i] = a3
    if not surface:                                        # body_accel (eq 2.15): M_inv rhs
        for i in range(6):                                 # tau + J^T b (as tau[:3] += ..., tau[3:] += ...)
            t_i = w[_TAU + i] + w[_TB + i] if (i < 3 or rot_bias) else w[_TAU + i]
            w[_RHS + i] = t_i - w[_G + i] - w[_CRB + i] - w[_CA + i] - w[_DR + i] + w[_MA + i]
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += P[6 * i + j] * w[_RHS + j]
            dx[7 + i] = acc
    else:
        e_air = P[_SURF + 9] * (1.0 - fi)                      # surface_body_accel
        z_dot = -st * x[7] + ctsf * x[8] + ctcf * x[9]
        for i in range(6):
            water = w[_CA + i] + w[_DR + i] - w[_MA + i]
            rhs = (w[_TAU + i] + fi * w[_TB + i] - w[_G + i] - w[_CRB + i] - fi * water
                   - e_air * w[_DN + i])
            if d_w > 0.0 and i < 3:                            # wave making at the waterline
                rhs -= d_w * z_dot * w[6 + i]
            w[_RHS + i] = rhs
            for j in range(6):
                w[_A + 6 * i + j] = P[36 + 6 * i + j] + fi * P[72 + 6 * i + j]
        for k in range(6):                                     # solve: Gaussian elimination, pivoting
            piv = k
            for i in range(k + 1, 6):
                if abs(w[_A + 6 * i + k]) > abs(w[_A + 6 * piv + k]):
                    piv = i
            if piv != k:
                for j in range(6):
                    w[_A + 6 * k + j], w[_A + 6 * piv + j] = w[_A + 6 * piv + j], w[_A + 6 * k + j]
                w[_RHS + k], w[_RHS + piv] = w[_RHS + piv], w[_RHS + k]
            for i in range(k + 1, 6):
                m = w[_A + 6 * i + k] / w[_A + 6 * k + k]
                for j in range(k, 6):
                    w[_A + 6 * i + j] -= m * w[_A + 6 * k + j]
                w[_RHS + i] -= m * w[_RHS + k]
        for k in range(5, -1, -1):
            acc = w[_RHS + k]
            for j in range(k + 1, 6):
                acc -= w[_A + 6 * k + j] * w[_RHS + j]
            w[_RHS + k] = acc / w[_A + 6 * k + k]
        for i in range(6):
            dx[7 + i] = w[_RHS + i]


@njit(cache=True)
def _plant_step(x0, u, b0, V_c, noise, row, gm, P, h, deriv_only, nsteps):
    """``nsteps`` plant steps of length h from (x0, b0) with u held; returns one output row
    per step, (nsteps, nx + 17): [x_new | euler(x_new) | tau | b_new | status | load power]
    (``deriv_only``: one row holding x_dot instead of x_new and nothing else computed; see
    ``plant_deriv``). It stops after a row whose status is not OK (the rows so far), and a
    bad command gives one row with its status. Step k uses the unit normals ``noise[row + k]``
    (the caller keeps row + nsteps within the block); each step is the single step's
    arithmetic, so n steps in one call are n calls bit for bit.

    RK4 (classical, quaternion renormalised after the step; without a lag the thrust state is
    the saturated command) of x_dot: eq 2.2 and the quaternion kinematics, eq 2.15
    (relative-velocity form, bias J^T b) below the surface band or its surface form inside it,
    and the thruster lag. Each block of x_dot is the vehicle.dynamics / vehicle.kinematics
    function named in its comment (in ``_deriv``).

    Then the bias of eq 2.16: with ``gm`` = [active, clamp, phi (n_b), sd (n_b), -b_max (n_b),
    b_max (n_b)] from ``GaussMarkov.kernel_coefficients`` and the unit normals ``noise[row]``,
    b_new = phi b + sd n, clamped as np.clip does (``GaussMarkov.step``); an inactive bias is
    copied. Then the battery's load at the end of the step (``Battery.step``'s sum).
    Status 1: the command is not finite (nothing was computed); 2: the new state is not finite."""
    nx = x0.shape[0]
    n = nx - 13
    nb = b0.shape[0]
    Y = np.empty((nsteps, nx + 17))
    o_e, o_t, o_b = nx, nx + 3, nx + 9
    for i in range(u.shape[0]):
        if not u[i] - u[i] == 0.0:                         # NaN or inf
            Y[0, o_b + nb] = STATUS_BAD_COMMAND
            return Y[:1]
    ks = np.empty(5 * nx)                                  # k1 .. k4, then the stage state
    xs = np.empty(nx)
    kd = np.empty(nx)
    w = np.empty(_F + n)
    x = np.empty(nx)                                       # the state and bias a step starts at
    b = np.empty(nb)
    for i in range(nx):
        x[i] = x0[i]
    for i in range(nb):
        b[i] = b0[i]
    for k in range(nsteps):
        y = Y[k]
        for i in range(nx):
            xs[i] = x[i]
            kd[i] = 0.0                                        # (the thrust rows stay 0 without a lag)
        for stage in range(1 if deriv_only else 4):               # k1 .. k4 at x, x + h/2 k1, x + h/2 k2, x + h k3
            _deriv(xs, u, b, V_c, P, w, kd)
            c = 0.5 * h if stage < 2 else h
            for i in range(nx):
                ks[stage * nx + i] = kd[i]
                xs[i] = x[i] + c * kd[i]
        if deriv_only:
            for i in range(nx):
                y[i] = kd[i]
            return Y[:1]
        c6 = h / 6.0
        for i in range(nx):
            y[i] = x[i] + c6 * (ks[i] + 2.0 * ks[nx + i] + 2.0 * ks[2 * nx + i] + ks[3 * nx + i])
        s = 0.0
        for i in range(3, 7):
            s += y[i] * y[i]
        nq = math.sqrt(s)
        for i in range(3, 7):
            y[i] /= nq
        thr = P[148] == 0.0
        f_min, f_max = P[149], P[150]
        if thr and P[151] <= 0.0:                              # ideal thrusters: state = saturated command
            for j in range(n):
                v = u[j] if u[j] >= f_min else f_min
                y[13 + j] = v if v <= f_max else f_max
        status = STATUS_OK
        for i in range(nx):
            if not y[i] - y[i] == 0.0:
                status = STATUS_DIVERGED
        q0, q1, q2, q3 = y[3], y[4], y[5], y[6]                # quat_to_euler
        y[o_e] = math.atan2(2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2))
        sth = 2 * (q0 * q2 - q1 * q3)
        sth = sth if sth < 1.0 else 1.0                        # max(-1.0, min(1.0, s))
        y[o_e + 1] = math.asin(sth if sth > -1.0 else -1.0)
        y[o_e + 2] = math.atan2(2 * (q1 * q2 + q0 * q3), 1 - 2 * (q2 * q2 + q3 * q3))
        if not thr:                                            # applied_tau
            for i in range(6):
                y[o_t + i] = u[i]
        else:
            lag = P[151] > 0.0
            for i in range(6):
                acc = 0.0
                for j in range(n):
                    if lag:
                        fj = y[13 + j]
                    else:
                        v = u[j] if u[j] >= f_min else f_min
                        fj = v if v <= f_max else f_max
                    acc += P[_HDR + i * n + j] * fj
                y[o_t + i] = acc
        if gm[0] != 0.0:                                       # GaussMarkov.step (eq 2.16)
            for i in range(nb):
                v = gm[2 + i] * b[i] + gm[2 + nb + i] * noise[row + k, i]
                if gm[1] != 0.0 and v == v:                    # np.clip(v, -b_max, b_max); NaN stays
                    v = v if v > gm[2 + 2 * nb + i] else gm[2 + 2 * nb + i]
                    v = v if v < gm[2 + 3 * nb + i] else gm[2 + 3 * nb + i]
                y[o_b + i] = v
        else:
            for i in range(nb):
                y[o_b + i] = b[i]
        y[o_b + nb] = status
        ob = _HDR + 6 * n                                      # Battery.step: the load at the step's end
        pw = 0.0
        if thr and P[ob] != 0.0:
            pw = P[ob + 1]
            for j in range(n):
                T = y[13 + j]
                if T != 0.0:
                    r = T * P[ob + 2] if T > 0.0 else -T * P[ob + 3]
                    pw += P[ob + 4 + j] * r * math.sqrt(r)
        y[o_b + nb + 1] = pw
        if y[o_b + nb] != STATUS_OK:                       # diverged: the rows up to this one
            return Y[:k + 1]
        for i in range(nx):                                # the next step starts here
            x[i] = y[i]
        for i in range(nb):
            b[i] = y[o_b + i]
    return Y


# What Python calls: the compiled _plant_step, or on a cold numba cache its interpreted code
# while a child process compiles it (auv/jit.py; the same rows bit for bit). One per
# process, as the dispatcher itself.
plant_kernel = BackgroundKernel(_plant_step, __name__, priority=0, _deriv=_deriv)


def plant_step(x: np.ndarray, u: np.ndarray, b: np.ndarray, V_c: np.ndarray, noise: np.ndarray,
               row: int, gm: np.ndarray, P: np.ndarray, h: float) -> np.ndarray:
    """One plant step of length h (see _plant_step): the output row
    [x_new | euler(x_new) | tau | b_new | status | load power]; the Plant calls the kernel."""
    return plant_kernel(x, u, b, V_c, noise, row, gm, P, h, False, 1)[0]


def plant_deriv(x: np.ndarray, u: np.ndarray, b: np.ndarray, V_c: np.ndarray,
                P: np.ndarray) -> np.ndarray:
    """x_dot of the plant state at x with u, b and V_c held (the kernel's first RK4 stage)."""
    x = np.ascontiguousarray(x, dtype=float)
    y = plant_kernel(x, np.ascontiguousarray(u, dtype=float), np.ascontiguousarray(b, dtype=float),
                    np.ascontiguousarray(V_c, dtype=float), _NO_NOISE, 0, _NO_GM, P, 0.0, True, 1)[0]
    if y[x.shape[0] + 15] == STATUS_BAD_COMMAND:
        raise ValueError("command contains NaN or inf")
    return y[:x.shape[0]].copy()


_NO_NOISE = np.zeros((1, 6))
_NO_GM = np.zeros(2 + 4 * 6)


def rk4_step(x: np.ndarray, h: float, u: np.ndarray, b: np.ndarray, V_c: np.ndarray,
             P: np.ndarray) -> np.ndarray:
    """One classical RK4 step of length h of the bare state (``plant_step`` without the bias
    and battery steps); the quaternion is renormalised afterwards. A non-finite command is a
    ValueError."""
    y = plant_kernel(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(u, dtype=float),
                    np.ascontiguousarray(b, dtype=float), np.ascontiguousarray(V_c, dtype=float),
                    _NO_NOISE, 0, _NO_GM, P, float(h), False, 1)[0]
    if y[x.shape[0] + 15] == STATUS_BAD_COMMAND:
        raise ValueError("command contains NaN or inf")
    return y[:x.shape[0]].copy()


def applied_tau(x: np.ndarray, u: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Generalised force of the actuators: tau = u (ideal 6-DOF) or B_T f (thrusters), f the
    thrust state with a lag or the saturated command without (the arithmetic of plant_step)."""
    if P[148] != 0.0:
        return np.array(u, dtype=float)
    f_min, f_max, T_lag = P[149], P[150], P[151]
    n = int(P[152])
    f = ([float(v) for v in x[13:13 + n]] if T_lag > 0.0 else
         [min(max(float(v), f_min), f_max) for v in u])
    tau = np.empty(6)
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += float(P[_HDR + i * n + j]) * f[j]
        tau[i] = acc
    return tau
