"""Closed-loop batch run: the plant and the autopilot object in one process.

The autopilot (``autopilot.core.Autopilot``) is stepped every control period with the sensor
samples released since its last tick; its command is held (zero-order hold) over the plant
steps in between, as on a real vehicle. With ``observer.feedback: truth`` the law is given the
plant state instead of the estimate (state-feedback studies; the processes never do this).

With a battery on the plant (``auv.vehicle.battery``) the log also has, per control tick, the
pack's true state at the tick: ``battery_voltage`` (V, terminal), ``battery_current`` (A),
``battery_remaining`` (state of charge, 0..1); the monitor's readings are in
``sim.samples["power"]`` when the suite has one.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from autopilot.core import MemoryLog
from autopilot.factory import build_autopilot, uses_estimate
from plant_sim.simulate import SimResult, simulate
from sensors.config import build_sensors
from auv.vehicle.messages import PlantState

from .run import build_plant
from auv.scenario import Scenario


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
    sensors = build_sensors(sc.sensors, sc.seed, plant.battery) \
        if (sc.sensors is not None and sc.observer is not None) else {}
    truth_feedback = ap.observer is None or not uses_estimate(sc)
    bat = plant.battery
    bat_log: dict[str, list[float]] = {"battery_voltage": [], "battery_current": [],
                                       "battery_remaining": []}

    def command(t: float, truth: PlantState | None) -> np.ndarray:
        if bat is not None:                 # one row per tick, as the autopilot's log
            bat_log["battery_voltage"].append(bat.voltage)
            bat_log["battery_current"].append(bat.current)
            bat_log["battery_remaining"].append(bat.soc)
        return ap.step(t, (truth.eta, truth.nu) if truth_feedback else None)

    sim = simulate(plant, sc.duration if duration is None else duration, command, sensors,
                   control_dt=1.0 / sc.control_rate, progress=progress, on_samples=ap.feed,
                   events=events, command_truth=truth_feedback)
    c = ap.counters()
    arrays = log.arrays()
    if bat is not None:
        arrays.update({k: np.array(v) for k, v in bat_log.items()})
    return ClosedLoopResult(sim=sim, log=arrays, faults=ap.ctrl.n_faults,
                            last_fault=ap.ctrl.last_fault,
                            rejected_fixes=c.get("rejected_fixes", 0),
                            rejected_samples=c.get("rejected_samples", 0), counters=c)
