"""What the observers share: the estimate they return and the sample bookkeeping."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Estimate:
    t: float
    eta: np.ndarray          # (6,) NED position and Euler angles
    nu: np.ndarray           # (6,) body velocities
