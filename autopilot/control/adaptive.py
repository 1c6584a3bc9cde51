"""Adaptive L2 disturbance attenuation, Theorem 4.3, in its general PCH form.

    phi_2       = -1/2 [1/gamma^2 I + h^T h] G1^T grad_Hs - Phi^T theta_hat
    theta_hat'  = (G1 Phi^T Q)^T grad_Hs                                   (eq 4.27 with K2)

Notation erratum: Theorem 4.3 prints h h^T; with h a row vector only h^T h has the size of
G1^T grad_Hs, as in eq 4.15. These functions serve the AUV controller and Example 4.1 alike.
"""
from __future__ import annotations

import numpy as np


def l2_damping(y: np.ndarray, gamma: float, h: np.ndarray | None, sign: float = -1.0) -> np.ndarray:
    """phi_2 of eq 4.15 for y = G1^T grad_Hs: sign * 1/2 [1/gamma^2 I + h^T h] y.

    ``sign=-1`` is eq 4.15 (a storage-function design); ``sign=+1`` reproduces eq 4.70 as printed.
    """
    out = y / gamma ** 2
    if h is not None:
        out = out + h * float(h @ y)          # h^T h y with h a row: h (h . y)
    return 0.5 * sign * out


def theta_hat_dot(G1: np.ndarray, Phi_T: np.ndarray, Q: np.ndarray, grad_Hs: np.ndarray) -> np.ndarray:
    """Estimator of Theorem 4.3: (G1 Phi^T Q)^T grad_Hs."""
    return (G1 @ Phi_T @ Q).T @ grad_Hs
