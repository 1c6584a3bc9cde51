"""One campaign run (on a Dask worker or in-process): load the scenario with the run's
overrides, run it closed-loop, score it, and classify its failure. Never raises: every problem
becomes the row's ``failure`` reason."""
from __future__ import annotations

import math
import os
import socket
import time

import numpy as np

from auv.vehicle.config import ConfigError

from .spec import METRICS, RunSpec

try:                                   # a Dask worker plugin when distributed is installed
    from distributed.diagnostics.plugin import WorkerPlugin
except ImportError:                    # pragma: no cover - serial mode needs no Dask
    WorkerPlugin = object              # type: ignore[misc,assignment]



def warm_numba() -> float:
    """Import the closed-loop stack and compile (or load from the cache) the kernels its runs
    call (``auv.batch.warm``), so that runs on this process do not pay for it: on a cold cache
    it waits for the compiled kernels (auv/jit.py), as a worker's runs would rather not be
    interpreted. Returns the seconds it took."""
    t0 = time.perf_counter()
    import auv.batch.closed_loop  # noqa: F401  (the autopilot stack, imported once per process)
    from auv.batch.warm import compile_kernels
    compile_kernels()
    return time.perf_counter() - t0


class WarmNumba(WorkerPlugin):
    """Per-worker setup: ``warm_numba`` once when the worker starts (or joins), not per run."""
    name = "auv-warm-numba"

    def setup(self, worker) -> None:       # noqa: D401 - WorkerPlugin API
        worker.auv_warm_s = warm_numba()


def _one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split())
    msg = msg if len(msg) <= 240 else msg[:237] + "..."
    return msg


def failure_row(spec: RunSpec, reason: str, wall: float | None = None) -> dict:
    row = {"run_id": spec.run_id, "group": spec.group, **spec.params, "seed": spec.seed,
           "failure": reason, **{m: None for m in METRICS}}
    row["wall_time_s"] = wall
    return row


def extra_metrics(sc, res, m: dict, capsize: float) -> dict:
    """Robustness figures beyond ``closed_loop_metrics``: roll over the whole run and the first
    time |roll| passes the capsize limit."""
    roll = np.abs(res.sim.euler[:, 0])
    over = np.flatnonzero(roll > capsize)
    return {"max_abs_roll_rad": float(np.nanmax(roll)) if roll.size else math.nan,
            "t_capsize_s": float(res.sim.t[over[0]]) if over.size else None}


def classify(m: dict, capsize: float) -> str:
    """The run's failure reason, '' when it did not fail."""
    if m.get("diverged_at_s") is not None:
        return f"diverged at {m['diverged_at_s']:.3g} s"
    if not m.get("finite", True) or not all(
            math.isfinite(m[k]) for k in ("rms_pos_error_m", "max_abs_roll_rad") if m.get(k) is not None):
        return "non-finite state or metric"
    if m.get("t_capsize_s") is not None:
        return (f"capsized: |roll| > {capsize:.3g} rad at {m['t_capsize_s']:.1f} s "
                f"(max {m['max_abs_roll_rad']:.2f} rad)")
    return ""


def run_one(spec: RunSpec) -> dict:
    """Run ``spec``; a row of the run table (``Campaign.columns``)."""
    t0 = time.perf_counter()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    try:
        from auv.batch.closed_loop import run_closed_loop
        from auv.batch.metrics import closed_loop_metrics
        from auv.batch.check import load_checked
        sc = load_checked(spec.scenario, spec.overrides)
        with np.errstate(all="ignore"):
            res = run_closed_loop(sc)
            m = closed_loop_metrics(sc, res)
            m.update(extra_metrics(sc, res, m, spec.capsize_roll_rad))
        reason = classify(m, spec.capsize_roll_rad)
        row = {"run_id": spec.run_id, "group": spec.group, **spec.params, "seed": sc.seed,
               "failure": reason}
        for k in METRICS:
            v = m.get(k)
            row[k] = float(v) if isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool) else v
    except ConfigError as exc:
        row = failure_row(spec, f"config error: {_one_line(exc)}")
    except Exception as exc:            # a numerical error, a bug: the row says which
        row = failure_row(spec, f"{type(exc).__name__}: {_one_line(exc)}")
    row["wall_time_s"] = time.perf_counter() - t0
    row["worker"] = worker
    return row
