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
from autopilot.observers.factory import build_observer
from sensors.config import build_sensors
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
    est_eta: list = field(default_factory=list)    # observer estimate at the control times
    est_nu: list = field(default_factory=list)
    true_eta: list = field(default_factory=list)
    true_nu: list = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: np.array(v) for k, v in self.__dict__.items() if v}
        return out


@dataclass
class ClosedLoopResult:
    sim: SimResult
    log: dict[str, np.ndarray]
    faults: int
    last_fault: str | None
    rejected_fixes: int = 0
    rejected_samples: int = 0


def run_closed_loop(sc: Scenario, progress: Callable[[float], None] | None = None,
                    duration: float | None = None) -> ClosedLoopResult:
    if sc.controller is None or sc.reference is None:
        raise ValueError("scenario has no controller/reference")
    plant = build_plant(sc)
    nominal = VehicleModel(sc.nominal)
    traj = build_reference(sc.reference, sc.duration)
    ctrl: SafeController = build_controller(sc.controller, nominal)
    dt_c = 1.0 / sc.control_rate
    log = ControlLog()
    ideal = plant.ideal
    thr = nominal.params.thrusters
    sensors = build_sensors(sc.sensors, sc.seed) if (sc.sensors is not None and sc.observer is not None) else {}
    observer, use_estimate = None, False
    if sc.observer is not None:
        init_err = sc.observer.section("initial_error", default={})
        e0 = np.concatenate([init_err.vector("position", 3, "m", default=[0.0] * 3),
                             np.radians(init_err.vector("euler_deg", 3, "deg", default=[0.0] * 3))])
        nu_e0 = init_err.vector("nu", 6, default=[0.0] * 6)
        s0 = plant.state
        observer = build_observer(sc.observer, nominal, s0.eta + e0, s0.nu + nu_e0, s0.t)
        use_estimate = sc.observer.string("feedback", default="estimate",
                                          choices=("estimate", "truth")) == "estimate"
    pending: list = []
    tau_applied = np.zeros(6)

    def command(t: float, truth: PlantState) -> np.ndarray:
        nonlocal tau_applied
        ref = traj(t)
        eta, nu = truth.eta, truth.nu
        if observer is not None:
            est = observer.update(t, pending, tau_applied)
            pending.clear()
            log.est_eta.append(est.eta)
            log.est_nu.append(est.nu)
            log.true_eta.append(truth.eta)
            log.true_nu.append(truth.nu)
            if use_estimate:
                eta, nu = est.eta, est.nu
        out = ctrl.step(t, eta, nu, ref, dt_c)
        u = out.tau if ideal else (out.thrust if out.thrust is not None else thr.allocate(out.tau))
        tau_applied = u if ideal else thr.B_T @ thr.saturate(u)
        log.t.append(t)
        log.eta_d.append(out.eta_d if out.eta_d is not None else ref.eta)
        log.ref_eta.append(ref.eta)
        log.tau_cmd.append(out.tau)
        log.u_cmd.append(u)
        log.H_s.append(out.H_s)
        if "theta_hat" in out.extra:
            log.theta_hat.append(out.extra["theta_hat"])
        return u

    sim = simulate(plant, sc.duration if duration is None else duration, command, sensors,
                   control_dt=dt_c, progress=progress, on_samples=pending.extend)
    return ClosedLoopResult(sim=sim, log=log.arrays(), faults=ctrl.n_faults,
                            last_fault=ctrl.last_fault,
                            rejected_fixes=getattr(observer, "rejected_fixes", 0),
                            rejected_samples=getattr(observer, "n_rejected", 0))
