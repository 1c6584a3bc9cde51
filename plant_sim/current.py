"""Ocean current: the Gauss-Markov bias b of eq 2.16 and an optional constant current velocity."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from auv.scenario.current import CurrentConfig
from auv.vehicle.processes import GaussMarkov

__all__ = ["CurrentConfig", "OceanCurrent"]


class OceanCurrent:
    """Holds the current bias process; ``step(h)`` advances it and returns b.

    The plant advances it inside its compiled step (``plant_sim.integrator.plant_step``) with
    ``gauss_markov`` (the process: its coefficients, noise rows and ``commit_steps``) and ``idle``;
    ``step`` is the same computation in numpy."""

    def __init__(self, cfg: CurrentConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.velocity_ned = cfg.velocity_ned.copy()
        self._gm = GaussMarkov(cfg.T, cfg.B, rng, b0=cfg.b0, b_max=cfg.b_max)
        self._idle = not (np.any(cfg.B) or np.any(cfg.b0))   # b stays 0 for ever: skip the steps

    @property
    def b(self) -> np.ndarray:
        return self._gm.b

    @property
    def gauss_markov(self) -> GaussMarkov:
        """The bias process of eq 2.16."""
        return self._gm

    @property
    def idle(self) -> bool:
        """True while b is zero and stays zero (B = 0): a step leaves it and draws nothing."""
        return self._idle

    def change(self, B=None, b_max=None, velocity_ned=None) -> None:
        """From now on: Gauss-Markov gains ``B`` (6) and clamps ``b_max`` (6) of eq 2.16 and / or
        the constant velocity (NED, m/s); None keeps the value in force. The bias keeps its value
        (it is clamped to a new b_max at the next step); T is unchanged. ``cfg`` follows."""
        gm = self._gm
        if B is not None:
            B = _vec(B, 6, "B")
            if np.any(B < 0):
                raise ValueError(f"current B: noise gains must be >= 0, got {B}")
            gm.B = B
            gm._h = None                          # GaussMarkov recomputes its step sd from B
            self._idle = not (np.any(B) or np.any(gm.b))
        if b_max is not None:
            b_max = _vec(b_max, 6, "b_max")
            if np.any(b_max < 0):
                raise ValueError(f"current b_max: clamps must be >= 0, got {b_max}")
            gm.b_max = None if np.all(np.isinf(b_max)) else b_max
        if velocity_ned is not None:
            self.velocity_ned = _vec(velocity_ned, 3, "velocity_ned")
        self.cfg = replace(self.cfg, B=gm.B.copy(),
                           b_max=self.cfg.b_max if b_max is None else b_max.copy(),
                           velocity_ned=self.velocity_ned.copy())

    def step(self, h: float) -> np.ndarray:
        """Advance b by h seconds (eq 2.16) and return it. With B = 0 a non-zero bias still
        decays as b0 e^{-t/T}; only a bias that is zero with B = 0 is left untouched."""
        if self._idle:
            return self._gm.b
        return self._gm.step(h)


def _vec(v, n: int, name: str) -> np.ndarray:
    a = np.array(v, dtype=float)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"current {name}: expected {n} finite numbers, got {v!r}")
    return a
