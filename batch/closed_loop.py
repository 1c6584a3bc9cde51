"""Closed-loop batch run: plant + controller (state feedback) at the controller's own rate.

The controller sees the truth (eta, nu) sampled every 1/rate s and its output is held
(zero-order hold) over the plant steps in between, as on a real vehicle.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from autopilot.control.base import SafeController
from autopilot.control.factory import build_controller
from autopilot.guidance.factory import build_reference
from plant_sim.simulate import SimResult, simulate
from vehicle.messages import PlantState
from vehicle.model import VehicleModel

from .run import build_plant
from .scenario import Scenario


@dataclass
class ControlLog:
    t: list = field(default_factory=list)
    eta_d: list = field(default_factory=list)      # desired pose used by the law
    ref_eta: list = field(default_factory=list)    # reference trajectory pose
    tau_cmd: list = field(default_factory=list)
    u_cmd: list = field(default_factory=list)      # what was sent to the plant
    H_s: list = field(default_factory=list)
    theta_hat: list = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: np.array(v) for k, v in self.__dict__.items() if v}
        return out


@dataclass
class ClosedLoopResult:
    sim: SimResult
    log: dict[str, np.ndarray]
    faults: int
    last_fault: str | None


def run_closed_loop(sc: Scenario, progress: Callable[[float], None] | None = None,
                    duration: float | None = None) -> ClosedLoopResult:
    if sc.controller is None or sc.reference is None:
        raise ValueError("scenario has no controller/reference")
    plant = build_plant(sc)
    nominal = VehicleModel(sc.nominal)
    traj = build_reference(sc.reference, sc.duration)
    ctrl: SafeController = build_controller(sc.controller, nominal, traj)
    dt_c = 1.0 / sc.control_rate
    log = ControlLog()
    ideal = plant.ideal

    def command(t: float, truth: PlantState) -> np.ndarray:
        ref = traj(t)
        out = ctrl.step(t, truth.eta, truth.nu, ref, dt_c)
        u = out.tau if ideal else (out.thrust if out.thrust is not None
                                   else nominal.params.thrusters.allocate(out.tau))
        log.t.append(t)
        log.eta_d.append(out.eta_d if out.eta_d is not None else ref.eta)
        log.ref_eta.append(ref.eta)
        log.tau_cmd.append(out.tau)
        log.u_cmd.append(u)
        log.H_s.append(out.H_s)
        if "theta_hat" in out.extra:
            log.theta_hat.append(out.extra["theta_hat"])
        return u

    sim = simulate(plant, sc.duration if duration is None else duration, command,
                   control_dt=dt_c, progress=progress)
    return ClosedLoopResult(sim=sim, log=log.arrays(), faults=ctrl.n_faults,
                            last_fault=ctrl.last_fault)
