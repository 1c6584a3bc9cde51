"""First-order Gauss-Markov processes (eq 2.16), used for the ocean-current bias and sensor biases.

    b_dot = -T^-1 b + B n,  n unit white noise

is integrated exactly over a step h: b_{k+1} = e^{-h/T} b_k + w_k with
w_k ~ N(0, B^2 T/2 (1 - e^{-2h/T})). The stationary standard deviation is B sqrt(T/2).
Each process owns its seeded numpy Generator; there is no global random state.

Speed: the unit normals are drawn in blocks of 1024 steps (the draws, and so every run, are
those of one ``standard_normal`` call per block); the step's coefficients e^{-h/T} and the
noise sd are computed once per step length h (and again when T, B or b_max are assigned), and
w = sd n once per block: a step is then two array operations (plus a clamp when b_max is set).
The plant steps the current's process inside its compiled step with the same arithmetic
(``kernel_coefficients``, ``take_noise``, ``commit_steps``).
"""
from __future__ import annotations

import numpy as np

BLOCK = 1024                      # steps of unit normals drawn at once


class GaussMarkov:
    """Vector first-order Gauss-Markov process with optional symmetric clamping."""

    def __init__(self, T: np.ndarray, B: np.ndarray, rng: np.random.Generator,
                 b0: np.ndarray | None = None, b_max: np.ndarray | None = None) -> None:
        T = np.broadcast_to(np.asarray(T, dtype=float), np.shape(B)).copy()
        B = np.asarray(B, dtype=float).copy()
        if np.any(T <= 0):
            raise ValueError("Gauss-Markov time constant T must be > 0")
        if np.any(B < 0):
            raise ValueError("Gauss-Markov noise gain B must be >= 0")
        self._T, self._B = T, B
        self.rng = rng
        self.b = np.zeros_like(B) if b0 is None else np.asarray(b0, dtype=float).copy()
        self.b_max = b_max
        self._h = None
        self._noise = np.empty((0,) + B.shape)   # unit normals drawn in blocks (fast)
        self._w = self._noise                    # sd * noise of the block, for the step length _h
        self._i = 0

    # parameters: assigning one makes the next step recompute its coefficients
    @property
    def T(self) -> np.ndarray:
        return self._T

    @T.setter
    def T(self, T) -> None:
        self._T = np.broadcast_to(np.asarray(T, dtype=float), self._B.shape).copy()
        self._h = None

    @property
    def B(self) -> np.ndarray:
        return self._B

    @B.setter
    def B(self, B) -> None:
        self._B = np.asarray(B, dtype=float)
        self._h = None

    @property
    def b_max(self) -> np.ndarray | None:
        """Clamp |b_i| <= b_max_i, or None (no clamp; also when every b_max is inf)."""
        return self._b_max

    @b_max.setter
    def b_max(self, b_max) -> None:
        self._b_max = (None if b_max is None or np.all(np.isinf(b_max))
                       else np.asarray(b_max, dtype=float))
        self._h = None

    @classmethod
    def from_sigma(cls, T, sigma, rng, b0=None, b_max=None) -> "GaussMarkov":
        """Parametrise by the stationary standard deviation sigma = B sqrt(T/2)."""
        T = np.asarray(T, dtype=float)
        sigma = np.asarray(sigma, dtype=float)
        return cls(T, sigma * np.sqrt(2.0 / np.broadcast_to(T, sigma.shape)), rng, b0, b_max)

    @property
    def sigma_stationary(self) -> np.ndarray:
        return self.B * np.sqrt(self.T / 2.0)

    def _set_h(self, h: float) -> None:
        """The exact discretisation's coefficients for steps of h (eq 2.16)."""
        self._h = h
        self._phi = np.exp(-h / self._T)
        self._sd = self._B * np.sqrt(self._T / 2.0 * (1.0 - self._phi ** 2))
        self._w = self._sd * self._noise
        bm = self._b_max
        self._lo = None if bm is None else -bm
        n = self._B.size
        self._kc = np.concatenate([[1.0, 0.0 if bm is None else 1.0], self._phi.ravel(),
                                   self._sd.ravel(),
                                   np.zeros(2 * n) if bm is None else np.concatenate([-bm, bm])])

    def _draw(self) -> None:
        self._noise = self.rng.standard_normal((BLOCK,) + self._B.shape)
        self._w = self._sd * self._noise
        self._i = 0

    def step(self, h: float) -> np.ndarray:
        """Advance by h seconds (exact discretisation of eq 2.16) and return b."""
        if h != self._h:
            self._set_h(h)
        if self._i >= len(self._noise):
            self._draw()
        b = self._phi * self.b
        b += self._w[self._i]                    # phi b + sd n, as one expression would give
        self._i += 1
        if self._b_max is not None:
            np.clip(b, self._lo, self._b_max, out=b)
        self.b = b
        return b

    # -- the compiled plant's path: the same step, its arithmetic done by plant_step ----------
    def kernel_coefficients(self, h: float) -> np.ndarray:
        """[1, clamp?, phi, sd, -b_max, b_max] for steps of h (see plant_sim.integrator)."""
        if h != self._h:
            self._set_h(h)
        return self._kc

    def take_noise(self) -> tuple[np.ndarray, int]:
        """The block of unit normals and the row of the next step (drawing a block if due)."""
        if self._i >= len(self._noise):
            self._draw()
        return self._noise, self._i

    def commit_steps(self, m: int, b: np.ndarray) -> None:
        """m steps computed elsewhere with the rows ``take_noise`` gave on: b is the bias
        after the last of them."""
        self._i += m
        self.b = b
