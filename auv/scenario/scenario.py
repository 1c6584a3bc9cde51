"""Scenario files (configs/scenarios/*.yaml): what to simulate, loaded and validated in one go.

Paths inside a scenario (vehicle, sensors) are relative to the scenario file.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from auv.vehicle.config import Section, load_yaml, merge
from auv.vehicle.model import VehicleParams, load_vehicle

from .actuators import ACTUATORS
from .components import ControllerSpec, ObserverSpec, parse_controller, parse_observer
from .current import CurrentConfig, parse_current
from .reference import ReferenceSpec, parse_reference
from .sensors import SensorsSpec, parse_sensor_suite
from .timing import control_steps


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    path: Path
    vehicle: VehicleParams
    sensors: SensorsSpec | None
    seed: int
    duration: float            # s
    dt: float                  # s, plant step
    actuator: str
    current: CurrentConfig
    position0: np.ndarray      # m NED
    euler0: np.ndarray         # rad
    nu0: np.ndarray
    command: np.ndarray        # constant command (thrusters N, or tau for the ideal actuator)
    nominal: VehicleParams     # what the autopilot believes (the file); ``vehicle`` is the truth
    controller: ControllerSpec | None = None
    reference: ReferenceSpec | None = None
    control_rate: float = 50.0     # Hz
    t_settle: float = 0.0          # s, metrics start after this transient
    t_metrics_end: float | None = None   # s, metrics stop here (default: the end)
    observer: ObserverSpec | None = None


# the keys each section takes, read below (controller and observer: their plugins declare
# theirs, auv/scenario/components.py; reference: auv/scenario/reference.py; sensors: in
# their factories, which declare their own keys per type); an unknown key is an error
TOP_KEYS = ("name", "description", "vehicle", "vehicle_overrides", "true_vehicle", "sensors", "sensor_overrides", "seed",
            "duration", "t_settle", "t_metrics_end", "plant", "current", "initial", "command",
            "reference", "controller", "observer")
PLANT_KEYS = ("dt", "actuator")
TRUE_VEHICLE_KEYS = ("added_mass_scale", "drag_scale")
INITIAL_KEYS = ("position", "euler_deg", "nu")


def load_scenario(path: str | Path, overrides: dict | None = None) -> Scenario:
    """Load a scenario; ``overrides`` (nested dict) changes keys before validation, e.g.
    ``{"duration": 60, "controller": {"gamma": 0.2}}`` (used by tests and studies).

    Every section is parsed here into typed objects (the plugins' ``parse`` for the
    controller, its guidance and the observer), so a misspelt key or a value of the wrong kind
    is a ConfigError from this function. What only building can show (gains that cannot place
    an observer's poles, axes the thrusters cannot actuate) is checked by building the run
    once at the edge: ``auv.batch.check.check_scenario``, which the command lines and the
    launchers call before anything runs."""
    path = Path(path)
    data = load_yaml(path)
    if overrides:
        data = merge(data, overrides)
    top = Section(data, path.name).check_keys(TOP_KEYS)
    base = path.parent
    vover = top.section("vehicle_overrides").data if top.has("vehicle_overrides") else None
    nominal = load_vehicle(_rel(base, top.string("vehicle"), top, "vehicle"), vover)
    pert = top.section("true_vehicle", default={}).check_keys(TRUE_VEHICLE_KEYS)
    vehicle = nominal.perturbed(
        added_mass_scale=pert.number("added_mass_scale", default=1.0, positive=True),
        drag_scale=pert.number("drag_scale", default=1.0, positive=True))
    sensors = None
    if top.has("sensors"):
        spath = _rel(base, top.string("sensors"), top, "sensors")
        over = top.section("sensor_overrides") if top.has("sensor_overrides") else None
        sensors = parse_sensor_suite(load_yaml(spath), spath.name, over)
    elif top.has("sensor_overrides"):
        raise top.error("sensor_overrides", "overrides a sensor suite, but the scenario has no 'sensors'")
    plant = top.section("plant", default={}).check_keys(PLANT_KEYS)
    actuator = plant.string("actuator", default="thrusters", choices=ACTUATORS)
    dt = plant.number("dt", "s", default=0.005, positive=True, hi=0.1)
    current = parse_current(top.section("current", default={}))
    if sensors is not None:       # a battery monitor reads the plant's battery (plant_sim.plant)
        sensors.check_battery(vehicle.battery is not None and actuator != "ideal")
    init = top.section("initial", default={}).check_keys(INITIAL_KEYS)
    cmd = top.section("command", default={})
    n_u = 6 if actuator == "ideal" else vehicle.thrusters.n
    key = "tau" if actuator == "ideal" else "thrust"
    cmd.check_keys((key,), f" with actuator {actuator!r}")
    command = cmd.vector(key, n_u, "N" if key == "thrust" else "N, N m", default=[0.0] * n_u)
    if top.has("observer") and not top.has("sensors"):
        raise top.error("sensors", "a scenario with an observer needs a sensor suite")
    if top.has("observer") and not top.has("controller"):
        raise top.error("observer", "an observer runs in the closed loop: the scenario needs a controller")
    if top.has("controller") and not top.has("reference"):
        raise top.error("reference", "a scenario with a controller needs a reference")
    if top.has("reference") and not top.has("controller"):
        raise top.error("reference", "a reference is followed by a controller: the scenario has none")
    controller = parse_controller(top.section("controller")) if top.has("controller") else None
    rate = 50.0 if controller is None else controller.rate
    if controller is not None:
        try:
            control_steps(1.0 / rate, dt)
        except ValueError as exc:
            raise top.section("controller").error("rate", str(exc)) from None
    duration = top.number("duration", "s", positive=True)
    sc = Scenario(
        name=top.string("name", default=path.stem),
        description=top.string("description", default=""),
        path=path, vehicle=vehicle, sensors=sensors,
        seed=top.integer("seed", default=0, lo=0),
        duration=duration,
        dt=dt, actuator=actuator, current=current,
        position0=init.vector("position", 3, "m", default=[0.0, 0.0, 0.0]),
        euler0=np.radians(init.vector("euler_deg", 3, "deg", default=[0.0, 0.0, 0.0])),
        nu0=init.vector("nu", 6, "m/s, rad/s", default=[0.0] * 6),
        command=command, nominal=nominal,
        controller=controller,
        reference=parse_reference(top.section("reference"), duration) if top.has("reference") else None,
        control_rate=rate,
        t_settle=top.number("t_settle", "s", default=0.0, nonneg=True),
        t_metrics_end=top.number("t_metrics_end", "s", positive=True) if top.has("t_metrics_end") else None,
        observer=parse_observer(top.section("observer")) if top.has("observer") else None)
    return sc


def _rel(base: Path, name: str, sec: Section, key: str) -> Path:
    p = (base / name).resolve()
    if not p.is_file():
        raise sec.error(key, f"file not found: {p}")
    return p
