"""In-process simulation loop: plant + a command source + sensors, returning time histories.

No clock and no I/O: used by the tests, the batch scenario runner and the demo command.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Union

import numpy as np

from auv.scenario.timing import control_steps  # noqa: F401  (re-exported: callers import it from here)
from sensors.base import PeriodicSensor
from auv.vehicle.messages import PlantState, SensorSample

from .events import TOL as EVENT_TOL, EventSchedule, as_schedule
from .plant import Plant, PlantDiverged

Command = Union[np.ndarray, Callable[[float, PlantState], np.ndarray]]


@dataclass
class SimResult:
    t: np.ndarray              # (N,) s
    position: np.ndarray       # (N, 3) m NED
    quaternion: np.ndarray     # (N, 4)
    euler: np.ndarray          # (N, 3) rad
    nu: np.ndarray             # (N, 6)
    thrust: np.ndarray         # (N, n_thr) N, actual thruster forces (lagged, saturated, zero
                               #   for a failed thruster)
    tau: np.ndarray            # (N, 6) applied generalised force
    u: np.ndarray              # (N, n_u) command held during the step that ends at t (as
                               #   commanded: a failed thruster's command is still in it)
    b: np.ndarray              # (N, 6) current bias
    samples: dict[str, list[SensorSample]] = field(default_factory=dict)
    wall_time_s: float = 0.0
    diverged_at: float | None = None   # s; the histories stop there when the plant diverged

    @property
    def eta(self) -> np.ndarray:
        return np.hstack([self.position, self.euler])


def euler_from_quaternions(q: np.ndarray) -> np.ndarray:
    """Vectorised ZYX Euler angles of an (N, 4) array of unit quaternions."""
    q0, q1, q2, q3 = q.T
    phi = np.arctan2(2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 ** 2 + q2 ** 2))
    theta = np.arcsin(np.clip(2 * (q0 * q2 - q1 * q3), -1.0, 1.0))
    psi = np.arctan2(2 * (q1 * q2 + q0 * q3), 1 - 2 * (q2 ** 2 + q3 ** 2))
    return np.column_stack([phi, theta, psi])


def simulate(plant: Plant, duration: float, command: Command,
             sensors: dict[str, PeriodicSensor] | None = None, control_dt: float | None = None,
             progress: Callable[[float], None] | None = None,
             on_samples: Callable[[list[SensorSample]], None] | None = None,
             events: EventSchedule | list | None = None, command_truth: bool = True) -> SimResult:
    """Run the plant for ``duration`` seconds from its current state.

    ``command`` is a constant command array or ``f(t, truth) -> u``; it is evaluated every
    ``control_dt`` seconds (default: every plant step) and held in between (zero-order hold).
    Row 0 of the result is the initial state; ``u[k]`` is the command applied on (t[k-1], t[k]].
    ``on_samples`` receives each batch of sensor samples as it becomes available (the
    autopilot's observer reads them there); all samples are also returned in ``samples``.
    ``events`` (an ``EventSchedule`` or a list of plant events) is applied once before the
    first step and after every step, before the sensors are polled (the plant process does
    the same, so a lockstep run with events is this computation); the transitions applied are
    in the schedule's ``log`` (pass an EventSchedule to read it). None (or no events) is the run without events, bit for bit.
    ``command_truth=False``: ``command`` is called with None for the truth (a command that does
    not read it, an output-feedback autopilot: the truth is not made for it).
    """
    sensors = sensors or {}
    events = as_schedule(events)
    if events is not None:
        events.check(plant, sensors)
        events.apply(plant.t, plant, sensors)
    n = int(round(duration / plant.dt))
    if n < 1:
        raise ValueError(f"duration {duration} s is shorter than one plant step ({plant.dt} s)")
    every = 1 if control_dt is None else control_steps(control_dt, plant.dt)
    X = np.empty((n + 1, plant.x.size))
    U = np.zeros((n + 1, plant.n_u))
    Bs = np.empty((n + 1, 6))
    T = np.empty(n + 1)
    T[0] = plant.t
    X[0], Bs[0] = plant.x, plant.current.b
    samples: dict[str, list[SensorSample]] = {k: [] for k in sensors}
    const = None if callable(command) else np.asarray(command, dtype=float)
    u = const
    suite = SensorSuite(sensors)
    report_every = max(1, n // 200)
    wall0 = time.perf_counter()
    diverged_at = None
    last = n
    nx, nb = plant.x.size, plant.current.b.size
    k = 0
    while k < n:
        if const is None and k % every == 0:
            u = np.asarray(command(plant.t, plant.state if command_truth else None), dtype=float)
        # the steps up to the next command, sensor sample or plant event, in one call: the
        # sensors are polled and the events applied after each step, and before that step
        # they would have had nothing to do
        w = min(n - k, (every - k % every) if const is None else n - k,
                plant.steps_until(suite.next_event))
        if events is not None:
            w = min(w, plant.steps_until(events.next_time, EVENT_TOL))
        try:
            Y = plant.advance(u, w)
        except PlantDiverged:
            diverged_at, last = plant.t, k
            break
        m = Y.shape[0]
        T[k + 1:k + m + 1] = plant.times(m)
        X[k + 1:k + m + 1] = Y[:, :nx]
        U[k + 1:k + m + 1] = u
        Bs[k + 1:k + m + 1] = Y[:, nx + 9:nx + 9 + nb]
        k += m
        if events is not None:
            events.apply(plant.t, plant, sensors)
        new = suite.poll(plant)
        if new:
            for smp in new:
                samples[smp.kind].append(smp)
            if on_samples is not None:
                on_samples(new)
        if progress is not None and ((k - 1) // report_every != (k - 1 - m) // report_every
                                     or k == n):
            progress(plant.t)
    wall = time.perf_counter() - wall0
    T, X, U, Bs = T[:last + 1], X[:last + 1], U[:last + 1], Bs[:last + 1]
    return result_from_history(plant, T, X, U, Bs, samples, wall, diverged_at)


def result_from_history(plant: Plant, T: np.ndarray, X: np.ndarray, U: np.ndarray, Bs: np.ndarray,
                        samples: dict[str, list[SensorSample]] | None = None, wall: float = 0.0,
                        diverged_at: float | None = None) -> SimResult:
    """A SimResult from recorded plant rows (time, state, held command, current bias): used by
    ``simulate`` and to read back the plant process's log."""
    quat = X[:, 3:7]
    thrust = X[:, 13:]
    thr = plant.model.params.thrusters
    if plant.ideal:
        tau = U.copy()
    else:        # the thrust state is the applied force (= saturate(U) without a lag, zero if failed)
        tau = thrust @ thr.B_T.T
    return SimResult(t=T, position=X[:, 0:3], quaternion=quat, euler=euler_from_quaternions(quat),
                     nu=X[:, 7:13], thrust=thrust, tau=tau, u=U, b=Bs, samples=samples or {},
                     wall_time_s=wall, diverged_at=diverged_at)


class SensorSuite:
    """The sensors polled together after each plant step (in a fixed order: ins, depth,
    beacon as configured), cheaply skipped until the next one has something to do."""

    def __init__(self, sensors: dict[str, PeriodicSensor]) -> None:
        self.sensors = sensors
        self._next = min((s.next_event for s in sensors.values()), default=np.inf)

    @property
    def next_event(self) -> float:
        """s, the earliest time a poll may have something to do."""
        return self._next

    def poll(self, plant: Plant) -> list[SensorSample]:
        if plant.t + 1e-9 < self._next:
            return []
        truth = plant.state
        out: list[SensorSample] = []
        for s in self.sensors.values():
            out.extend(s.poll(truth))
        self._next = min(s.next_event for s in self.sensors.values())
        return out
