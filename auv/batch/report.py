"""``auv report RUN.mcap [MORE.mcap ...]``: the metrics and the plots of a run, from its MCAP
log alone (``auv sim``'s ``run.mcap``; the processes' files of one run are merged).

The truth, the autopilot's per-tick log, the counters and the run info (t_settle,
t_metrics_end, thruster limits) are read back (``auv.record.reader``) into the arrays
``auv.batch.metrics`` and ``auv.batch.plots`` take, so the figures are those of the run's own
``metrics.json``. A file cut short by a kill is read up to the cut: the metrics are those of
the part that ran.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rich.table import Table

from auv.record.reader import RunData
from plant_sim.simulate import SimResult

from .closed_loop import ClosedLoopResult


@dataclass(frozen=True)
class _Thrusters:
    f_min: float
    f_max: float


@dataclass(frozen=True)
class _Vehicle:
    thrusters: _Thrusters


@dataclass(frozen=True)
class RunScenario:
    """What ``closed_loop_metrics`` reads of a scenario, from ``/run/info``."""

    name: str
    t_settle: float
    t_metrics_end: float | None
    vehicle: _Vehicle


def scenario_of(data: RunData) -> RunScenario:
    info = data.info
    thr = info.get("thrusters") or {}
    missing = [k for k in ("t_settle_s",) if k not in info] + \
        [f"thrusters.{k}" for k in ("f_min", "f_max") if k not in thr]
    if missing:
        raise ValueError(f"/run/info lacks {', '.join(missing)}: not a run the report can score")
    return RunScenario(str(info.get("scenario", "run")), float(info["t_settle_s"]),
                       None if info.get("t_metrics_end_s") is None else float(info["t_metrics_end_s"]),
                       _Vehicle(_Thrusters(float(thr["f_min"]), float(thr["f_max"]))))


def sim_of(data: RunData) -> SimResult:
    """The truth histories (``/truth``) as the ``SimResult`` the run had."""
    tr = data.columns("/truth")
    if not tr:
        raise ValueError("no /truth messages: nothing to score")
    end = data.end or {}

    def mat(name: str) -> np.ndarray:
        v = tr[name]
        return v if isinstance(v, np.ndarray) and v.ndim == 2 else np.zeros((len(tr["t"]), 0))

    return SimResult(t=tr["t"], position=tr["position"], quaternion=tr["quaternion"],
                     euler=tr["euler"], nu=tr["nu"], thrust=mat("thrust"), tau=tr["tau"],
                     u=mat("u"), b=tr["b"], samples={},
                     wall_time_s=float(end.get("wall_time_s", float("nan"))),
                     diverged_at=end.get("diverged_at_s", _diverged(data)))


def _diverged(data: RunData) -> float | None:
    for ev in data.json.get("/events/plant", []):
        if ev.get("kind") == "diverged":
            return float(ev["t"])
    return None


def closed_loop_of(data: RunData) -> ClosedLoopResult:
    """The ``ClosedLoopResult`` of a closed-loop run's log."""
    sim = sim_of(data)
    log = data.autopilot_log()
    if not log:
        raise ValueError("no /command messages: an open-loop run has no closed-loop metrics")
    end = data.end or {}
    counters = data.counters()
    return ClosedLoopResult(
        sim=sim, log=log,
        faults=int(end.get("controller_faults", counters.get("controller_faults", 0))),
        last_fault=end.get("last_fault"),
        rejected_fixes=int(end.get("rejected_fixes", counters.get("rejected_fixes", 0))),
        rejected_samples=int(end.get("rejected_samples", counters.get("rejected_samples", 0))),
        counters=counters)


def metrics_of(data: RunData) -> dict:
    """``metrics.json`` of a run, from its log."""
    from .metrics import closed_loop_metrics
    return closed_loop_metrics(scenario_of(data), closed_loop_of(data))


def metrics_table(m: dict, title: str) -> Table:
    table = Table(title=title)
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for k, v in m.items():
        if isinstance(v, list):
            v = "[" + ", ".join(f"{x:.3g}" for x in v) + "]"
        table.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    return table
