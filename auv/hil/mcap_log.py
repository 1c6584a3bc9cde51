"""The MCAP logs of the process stack: each process writes its own file in the run folder as
it goes, ``plant.mcap`` (the ``plant`` topics of ``auv.record.topics``: truth per plant step,
sensor samples as released, plant events) and ``autopilot.mcap`` (estimate, reference and
desired attitude, command, loop statistics, counters, failsafes and mode changes), through
``auv.record.recorder.Recorder``. Its flush thread puts the chunk in progress on disk every
second, so a killed process loses at most its last second.

This module is the glue at the process edge: the recorders of the two processes (the run's
only log; ``--no-mcap`` switches them off and the processes write the older npz chunks of
``auv.hil.log`` instead, for the cost benchmark), and the read-back of a run folder into the
``SimResult`` and the autopilot log that ``auv.hil.launcher.collect`` scores (the arrays the
npz chunks gave, so ``metrics.json`` is unchanged), and into the rows of the plant and the
autopilot (``process_logs``) that the tests compare with a batch run.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import numpy as np

from auv.record.recorder import Recorder

if TYPE_CHECKING:                  # the reader (and the mcap package) only where a run is read back
    from auv.record.reader import RunData

FILES = {"plant": "plant.mcap", "autopilot": "autopilot.mcap"}


def add_mcap_args(ap) -> None:
    ap.add_argument("--no-mcap", action="store_true",
                    help="write the npz chunks (plant.NNNNN.npz / autopilot.NNNNN.npz) instead "
                         "of the MCAP log (plant.mcap / autopilot.mcap); for measuring the cost "
                         "of logging")


def open_recorder(sc, out: Path, role: str, enabled: bool = True) -> Recorder | None:
    """The recorder of one process (``role`` plant or autopilot) on ``out/<role>.mcap``, with
    the scenario's run info (``/run/info``: what ``auv report`` needs); None when disabled."""
    if not enabled:
        return None
    from auv.record.info import recorder_for
    # uncompressed: lz4 on the loop's thread cost 0.8 ms per lockstep tick (+55 % against
    # +15 % uncompressed, benchmarks/bench_hil.py --lockstep-only) for files only 1.6x smaller
    return recorder_for(sc, Path(out) / FILES[role], source=role, compression=None)


def run_files(paths: Iterable[str | Path]) -> list[Path]:
    """The MCAP files of ``paths``: a file is itself; a folder gives its ``plant.mcap`` and
    ``autopilot.mcap`` (a process run) or else its ``*.mcap`` (e.g. ``auv sim``'s run.mcap).
    Raises FileNotFoundError when a path gives none."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            got = [p / f for f in FILES.values() if (p / f).is_file()] or sorted(p.glob("*.mcap"))
            if not got:
                raise FileNotFoundError(f"no MCAP file in {p}")
            out.extend(got)
        elif p.is_file():
            out.append(p)
        else:
            raise FileNotFoundError(f"no such file or folder: {p}")
    return out


def read_folder(out: Path) -> RunData:
    """The run of a process-stack folder (plant.mcap + autopilot.mcap merged)."""
    from auv.record.reader import read_run
    return read_run(run_files([out]))


def cut_to_truth(data: RunData) -> RunData:
    """A run cut short (a process killed): keep each per-tick and sample topic to the span
    the truth covers, so the metrics are those of the part both processes ran. In place."""
    tr = data.columns("/truth")
    if not tr or not len(tr["t"]):
        return data
    t_end = float(tr["t"][-1])
    for topic, cols in data.topics.items():
        if topic == "/truth":
            continue
        t = cols.get("t", cols.get("t_arrival"))
        if not isinstance(t, np.ndarray) or not len(t) or t[-1] <= t_end:
            continue
        n = int(np.searchsorted(t, t_end, side="right"))
        data.topics[topic] = {k: v[:n] for k, v in cols.items()}
    return data


def history_from_mcap(sc, data: RunData):
    """(SimResult, autopilot log) of a process run's MCAP, built as ``collect`` builds them
    from the npz chunks: the plant rows (t, x = position, quaternion, nu, thrust; the command
    held u; the bias b) through ``plant_sim.simulate.result_from_history``, so euler and tau are
    computed as before; the log is ``RunData.autopilot_log``."""
    from auv.batch.run import build_plant
    from plant_sim.simulate import result_from_history

    rows = plant_rows(data)
    sim = result_from_history(build_plant(sc), rows["t"], rows["x"], rows["u"], rows["b"])
    return sim, data.autopilot_log()


def plant_rows(data: RunData) -> dict[str, np.ndarray]:
    """The plant's rows of a process run's MCAP, as its npz chunks held them: t, x (position,
    quaternion, nu, thrust: the integrator's state), u (the command held), b (current bias)."""
    tr = data.columns("/truth")
    if not tr:
        raise ValueError("no /truth messages in the plant's MCAP")
    n = len(tr["t"])
    th = tr.get("thrust")
    th = th if isinstance(th, np.ndarray) and th.ndim == 2 else np.zeros((n, 0))
    u = tr.get("u")
    u = u if isinstance(u, np.ndarray) and u.ndim == 2 else np.zeros((n, 0))
    return {"t": tr["t"], "x": np.hstack([tr["position"], tr["quaternion"], tr["nu"], th]),
            "u": u, "b": tr["b"]}


def process_logs(out: Path) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(plant rows, autopilot log) of a process run folder: from its MCAP logs, or from the
    npz chunks of a ``--no-mcap`` run."""
    out = Path(out)
    if all((out / f).is_file() for f in FILES.values()):
        data = read_folder(out)
        return plant_rows(data), data.autopilot_log()
    from .log import read_log
    return read_log(out, "plant"), read_log(out, "autopilot")
