"""The INS model's per-sample numerics as one compiled call (``sensors.ins``): the three
Gauss-Markov bias steps, the white noise, the attitude wrap and the dead-reckoning step.

Written operation for operation as the Python float code it replaced, so the samples are that
code's bit for bit: the same expressions in the same order; the dead-reckoning product
J1(attitude) v is ``np.dot``, which numba hands to BLAS's dgemv as numpy's ``@`` did (the same
last bits: ``tests/test_core_speed.py`` replays the recorded samples). The random numbers are
drawn outside, by the sensor's own Generator, in the order the model documents.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from auv.jit import BackgroundKernel


@njit(cache=True, error_model="numpy")
def _ins_measure(truth_euler, truth_nu, h, bias, phi, sd, noise, w, sigma, pos, att, omega, vel):
    """One INS sample, in place. ``bias`` (3 x 3: attitude, gyro, velocity) steps as
    b = phi b + sd n (eq 2.16, discretised over h; ``noise``: each channel's unit normals for
    this step) when h > 0; then the measured attitude (wrapped to (-pi, pi]), body rates and
    body velocity = truth + bias + sigma w (``w``: 9 unit normals, the channels in order); and,
    when h > 0, the dead-reckoned position ``pos`` += J1(attitude) velocity h (eq 2.3)."""
    if h > 0:
        for c in range(3):
            for i in range(3):
                bias[c, i] = phi[c, i] * bias[c, i] + sd[c, i] * noise[c, i]
    sa, sg, sv = sigma[0], sigma[1], sigma[2]
    for i in range(3):
        a = truth_euler[i] + bias[0, i] + sa * w[i]
        att[i] = math.atan2(math.sin(a), math.cos(a))
        omega[i] = truth_nu[3 + i] + bias[1, i] + sg * w[3 + i]
        vel[i] = truth_nu[i] + bias[2, i] + sv * w[6 + i]
    if h > 0:
        cf, sf = math.cos(att[0]), math.sin(att[0])
        ct, st = math.cos(att[1]), math.sin(att[1])
        cp, sp = math.cos(att[2]), math.sin(att[2])
        R = np.empty((3, 3))                       # J1 (eq 2.3), as kinematics.J1 builds it
        R[0, 0], R[0, 1], R[0, 2] = cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st
        R[1, 0], R[1, 1], R[1, 2] = sp * ct, cp * cf + sf * st * sp, -cp * sf + sp * cf * st
        R[2, 0], R[2, 1], R[2, 2] = -st, ct * sf, cf * ct
        d = np.dot(R, vel)
        for i in range(3):
            pos[i] = pos[i] + d[i] * h


ins_measure = BackgroundKernel(_ins_measure, __name__)
