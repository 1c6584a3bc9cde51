"""Closed-loop batch run: the plant and the autopilot object in one process.

The autopilot (``autopilot.core.Autopilot``) is stepped every control period with the sensor
samples released since its last tick; its command is held (zero-order hold) over the plant
steps in between, as on a real vehicle. With ``observer.feedback: truth`` the law is given the
plant state instead of the estimate (state-feedback studies; the processes never do this).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from autopilot.core import MemoryLog
from autopilot.factory import build_autopilot, uses_estimate
from plant_sim.simulate import SimResult, simulate
from sensors.config import build_sensors
from vehicle.messages import PlantState

from .run import build_plant
from .scenario import Scenario


@dataclass
class ClosedLoopResult:
    sim: SimResult
    log: dict[str, np.ndarray]
    faults: int
    last_fault: str | None
    rejected_fixes: int = 0
    rejected_samples: int = 0
    counters: dict | None = None


def run_closed_loop(sc: Scenario, progress: Callable[[float], None] | None = None,
                    duration: float | None = None, events=None) -> ClosedLoopResult:
    """``events``: a plant event schedule (``plant_sim.events``), e.g. a mission's
    ``events_for("plant")``, applied in-process as the plant process applies them."""
    plant = build_plant(sc)
    log = MemoryLog()
    ap = build_autopilot(sc, log)
    sensors = build_sensors(sc.sensors, sc.seed) if (sc.sensors is not None and sc.observer is not None) else {}
    truth_feedback = ap.observer is None or not uses_estimate(sc)

    def command(t: float, truth: PlantState) -> np.ndarray:
        return ap.step(t, (truth.eta, truth.nu) if truth_feedback else None)

    sim = simulate(plant, sc.duration if duration is None else duration, command, sensors,
                   control_dt=1.0 / sc.control_rate, progress=progress, on_samples=ap.feed,
                   events=events)
    c = ap.counters()
    return ClosedLoopResult(sim=sim, log=log.arrays(), faults=ap.ctrl.n_faults,
                            last_fault=ap.ctrl.last_fault,
                            rejected_fixes=c.get("rejected_fixes", 0),
                            rejected_samples=c.get("rejected_samples", 0), counters=c)
