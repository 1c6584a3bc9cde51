"""What a run's log says about the run (``/run/info``) and a Recorder set up for a scenario:
the plant process, the autopilot process and ``auv sim`` write the same run info."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from auv.scenario import Scenario
from auv.vehicle.mission import DEFAULT_ORIGIN, Origin

from .recorder import Recorder, VehicleGeometry


def run_info(sc: Scenario, source: str, **extra) -> dict:
    """``/run/info`` of a scenario run: what ``auv report`` needs for the metrics
    (t_settle, t_metrics_end, the thrusters' limits) and what the run was."""
    thr = sc.vehicle.thrusters
    info = {
        "source": source, "scenario": sc.name, "description": sc.description,
        "scenario_file": str(sc.path), "seed": sc.seed, "duration_s": sc.duration,
        "plant_dt_s": sc.dt, "actuator": sc.actuator, "control_rate_hz": sc.control_rate,
        "t_settle_s": sc.t_settle, "t_metrics_end_s": sc.t_metrics_end,
        "controller": None if sc.controller is None else getattr(sc.controller, "type", None),
        "observer": None if sc.observer is None else getattr(sc.observer, "type", None),
        "thrusters": {"n": thr.n, "names": list(thr.names), "f_min": float(thr.f_min),
                      "f_max": float(thr.f_max), "positions": np.asarray(thr.positions).tolist(),
                      "directions": np.asarray(thr.directions).tolist(),
                      "time_constant": float(thr.time_constant)},
        "hull": {"length": float(sc.vehicle.hull_length),
                 "diameter": float(sc.vehicle.hull_diameter)},
    }
    info.update(extra)
    return info


def recorder_for(sc: Scenario, path: Path, source: str, origin: Origin = DEFAULT_ORIGIN,
                 **kw) -> Recorder:
    """A Recorder on ``path`` with the scenario's run info, hull and origin."""
    o = {"lat": origin.lat, "lon": origin.lon, "alt": origin.alt}
    return Recorder(path, info=run_info(sc, source, origin=o), vehicle=VehicleGeometry.of(sc.vehicle),
                    origin=origin, name=source, **kw)
