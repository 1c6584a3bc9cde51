"""The plant: the "true" vehicle, its actuators and the ocean, advanced in fixed RK4 steps.

Pure core: no clock, no I/O. ``step(u)`` advances one step of ``dt`` with the command ``u``
held (zero-order hold): thruster force commands (N, one per thruster) for
``actuator="thrusters"`` or a 6-DOF generalised force for ``actuator="ideal"``.

Thruster failures (``plant_sim.events``): ``thruster_mask`` holds 1 (working) or 0 (failed)
per thruster; ``step`` multiplies the command by it before the integrator, so a failed thruster
produces no force whatever it is commanded (with a lag, its force decays with the lag's time
constant). The plant applies it, not the autopilot. All ones (the default) skips the product:
the no-failure path is the computation it always was.

Battery (``vehicle.battery``): a vehicle with a ``battery:`` section and thrusters gets
``plant.battery``, stepped after each RK4 step with the thrust the thrusters apply at its end
(the lagged, saturated, masked thrust state), so the plant process and the in-process loop
drain it alike; it does not act on the dynamics. The ideal 6-DOF actuator has no thrusters to
draw power: ``battery`` is None there, as for a vehicle without a battery.
"""
from __future__ import annotations

import math

import numpy as np

from vehicle.battery import Battery
from vehicle.kinematics import quat_from_euler, quat_to_euler
from vehicle.messages import PlantState
from vehicle.model import VehicleModel

from .current import CurrentConfig, OceanCurrent
from .integrator import applied_tau, pack_params, rk4_step

ACTUATORS = ("thrusters", "ideal")


class PlantDiverged(RuntimeError):
    """The integrated state became non-finite (e.g. a huge command made RK4 unstable)."""



class Plant:
    def __init__(self, model: VehicleModel, dt: float = 0.005, actuator: str = "thrusters",
                 current: CurrentConfig | None = None, seed: int = 0) -> None:
        if not dt > 0:
            raise ValueError(f"plant dt must be > 0 s, got {dt}")
        if actuator not in ACTUATORS:
            raise ValueError(f"actuator must be one of {ACTUATORS}, got {actuator!r}")
        self.model = model
        self.dt = float(dt)
        self.actuator = actuator
        self.ideal = actuator == "ideal"
        thr = model.params.thrusters
        self.n_u = 6 if self.ideal else thr.n
        self._P = pack_params(model, self.ideal)
        self.current = OceanCurrent(current or CurrentConfig.none(), np.random.default_rng(seed))
        self._n_thr = 0 if self.ideal else thr.n
        self._mask = np.ones(self._n_thr)
        self._masked = False                 # any thruster failed (else step skips the product)
        bat = model.params.battery
        self.battery = None if (bat is None or self.ideal) else Battery(bat, thr.f_max, thr.f_min)
        self.reset()

    @property
    def thruster_mask(self) -> np.ndarray:
        """Per thruster 1.0 (working) or 0.0 (failed), read-only; assign a new array to change it
        (kept across ``reset``: a failure is the hardware's, not the state's)."""
        m = self._mask.view()
        m.flags.writeable = False
        return m

    @thruster_mask.setter
    def thruster_mask(self, mask) -> None:
        if self.ideal:
            raise ValueError("the ideal 6-DOF actuator has no thrusters to fail")
        m = np.array(mask, dtype=float)
        if m.shape != (self._n_thr,) or not np.all((m == 0.0) | (m == 1.0)):
            raise ValueError(f"thruster_mask must be {self._n_thr} values of 0 or 1, got {mask!r}")
        self._mask = m
        self._masked = not bool(np.all(m == 1.0))

    def reset(self, position=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), nu=(0.0,) * 6,
              t: float = 0.0) -> None:
        x = np.zeros(13 + self._n_thr)
        x[0:3] = position
        x[3:7] = quat_from_euler(np.asarray(euler, dtype=float))
        x[7:13] = nu
        self.x = x
        self._t0 = float(t)
        self._k = 0
        self.t = self._t0
        self._u = np.zeros(self.n_u)

    def step(self, u: np.ndarray) -> None:
        """Advance one step of dt with command u held (read the truth from ``state``)."""
        if type(u) is not np.ndarray or u.dtype != np.float64:
            u = np.asarray(u, dtype=float)
        if u.shape != (self.n_u,):
            raise ValueError(f"command must have {self.n_u} elements, got shape {u.shape}")
        if self._masked:
            u = u * self._mask                         # failed thrusters give no force
        xn = rk4_step(self.x, self.dt, u, self.current.b, self.current.velocity_ned, self._P)
        if not math.isfinite(xn.sum()):
            raise PlantDiverged(f"plant state became non-finite at t = {self.t + self.dt:.3f} s "
                                f"(command {u})")
        self.x = xn
        self._u = u                 # as applied (masked); rk4_step rejected a non-finite u
        if self.battery is not None:
            self.battery.step(xn[13:], self.dt)       # the thrust applied (module doc)
        self.current.step(self.dt)
        self._k += 1
        self.t = self._t0 + self._k * self.dt     # no accumulated round-off

    @property
    def state(self) -> PlantState:
        x = self.x
        q = x[3:7].copy()
        tau = applied_tau(x, self._u, self._P)
        return PlantState(t=self.t, position=x[0:3].copy(), quaternion=q, euler=quat_to_euler(q),
                          nu=x[7:13].copy(), thrust=x[13:].copy(), tau=tau,
                          b=self.current.b.copy())
