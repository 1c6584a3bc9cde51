"""A run folder's numpy files, as ``auv sim`` and ``auv run`` / ``auv hil`` write them:
``history.npz`` (the plant's states, thrusts and forces per plant step) and
``control_log.npz`` (the autopilot's row per control tick).

Stored without compression: float64 series deflate by 1.4x only (43 of 61 MB for the
1030 s harbour_box run), and zlib took 3.5 s of CPU for it, against 0.13 s stored."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np


def save_histories(out: Path, sim, log: Mapping[str, np.ndarray] | None = None) -> None:
    """``history.npz`` from a simulation result (``plant_sim.simulate.SimResult``), and
    ``control_log.npz`` from a control log when there is one."""
    np.savez(out / "history.npz", t=sim.t, position=sim.position, euler=sim.euler,
             quaternion=sim.quaternion, nu=sim.nu, thrust=sim.thrust, tau=sim.tau, u=sim.u, b=sim.b)
    if log is not None:
        np.savez(out / "control_log.npz", **log)
