"""First-order Gauss-Markov processes (eq 2.16), used for the ocean-current bias and sensor biases.

    b_dot = -T^-1 b + B n,  n unit white noise

is integrated exactly over a step h: b_{k+1} = e^{-h/T} b_k + w_k with
w_k ~ N(0, B^2 T/2 (1 - e^{-2h/T})). The stationary standard deviation is B sqrt(T/2).
Each process owns its seeded numpy Generator; there is no global random state.
"""
from __future__ import annotations

import numpy as np


class GaussMarkov:
    """Vector first-order Gauss-Markov process with optional symmetric clamping."""

    def __init__(self, T: np.ndarray, B: np.ndarray, rng: np.random.Generator,
                 b0: np.ndarray | None = None, b_max: np.ndarray | None = None) -> None:
        self.T = np.broadcast_to(np.asarray(T, dtype=float), np.shape(B)).copy()
        self.B = np.asarray(B, dtype=float).copy()
        if np.any(self.T <= 0):
            raise ValueError("Gauss-Markov time constant T must be > 0")
        if np.any(self.B < 0):
            raise ValueError("Gauss-Markov noise gain B must be >= 0")
        self.rng = rng
        self.b = np.zeros_like(self.B) if b0 is None else np.asarray(b0, dtype=float).copy()
        self.b_max = None if b_max is None or np.all(np.isinf(b_max)) else np.asarray(b_max, dtype=float)
        self._h = None
        self._noise = np.empty((0,) + self.B.shape)   # unit normals drawn in blocks (fast)
        self._i = 0

    @classmethod
    def from_sigma(cls, T, sigma, rng, b0=None, b_max=None) -> "GaussMarkov":
        """Parametrise by the stationary standard deviation sigma = B sqrt(T/2)."""
        T = np.asarray(T, dtype=float)
        sigma = np.asarray(sigma, dtype=float)
        return cls(T, sigma * np.sqrt(2.0 / np.broadcast_to(T, sigma.shape)), rng, b0, b_max)

    @property
    def sigma_stationary(self) -> np.ndarray:
        return self.B * np.sqrt(self.T / 2.0)

    def step(self, h: float) -> np.ndarray:
        """Advance by h seconds (exact discretisation of eq 2.16) and return b."""
        if h != self._h:
            self._h = h
            self._phi = np.exp(-h / self.T)
            self._sd = self.B * np.sqrt(self.T / 2.0 * (1.0 - self._phi ** 2))
        if self._i >= len(self._noise):
            self._noise = self.rng.standard_normal((1024,) + self.B.shape)
            self._i = 0
        b = self._phi * self.b + self._sd * self._noise[self._i]
        self._i += 1
        if self.b_max is not None:
            np.clip(b, -self.b_max, self.b_max, out=b)
        self.b = b
        return b
