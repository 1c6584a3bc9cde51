"""The plant: the "true" vehicle, its actuators and the ocean, advanced in fixed RK4 steps.

Pure core: no clock, no I/O. ``step(u)`` advances one step of ``dt`` with the command ``u``
held (zero-order hold): thruster force commands (N, one per thruster) for
``actuator="thrusters"`` or a 6-DOF generalised force for ``actuator="ideal"``.

Thruster failures (``plant_sim.events``): ``thruster_mask`` holds 1 (working) or 0 (failed)
per thruster; ``step`` multiplies the command by it before the integrator, so a failed thruster
produces no force whatever it is commanded (with a lag, its force decays with the lag's time
constant). The plant applies it, not the autopilot. All ones (the default) skips the product:
the no-failure path is the computation it always was.

Battery (``auv.vehicle.battery``): a vehicle with a ``battery:`` section and thrusters gets
``plant.battery``, stepped after each RK4 step with the thrust the thrusters apply at its end
(the lagged, saturated, masked thrust state), so the plant process and the in-process loop
drain it alike; it does not act on the dynamics. The ideal 6-DOF actuator has no thrusters to
draw power: ``battery`` is None there, as for a vehicle without a battery.

Speed: a step is one compiled call (``plant_sim.integrator.plant_step``: RK4, the current's
bias step, the battery's load, and the Euler angles and actuator force of the new state), so
``state`` is one copy of that output row cut into the message's arrays.
"""
from __future__ import annotations

import math

import numpy as np

from auv.scenario.actuators import ACTUATORS
from auv.vehicle.battery import Battery
from auv.vehicle.messages import PlantState
from auv.vehicle.model import VehicleModel

from .current import CurrentConfig, OceanCurrent
from .integrator import (STATUS_BAD_COMMAND, STATUS_OK, _NO_GM, _NO_NOISE, plant_kernel,
                         applied_tau, pack_params)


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
        self._P = pack_params(model, self.ideal, self.battery)
        self._P_battery = self.battery           # the battery whose coefficients _P holds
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

    @property
    def x(self) -> np.ndarray:
        """The state [p_n, q, nu, f] (plant_sim.integrator); a new array after every step."""
        return self._x

    @x.setter
    def x(self, x) -> None:
        self._x = np.array(x, dtype=float)
        self._y = self._row(self._x, self._u)

    def _row(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """plant_step's output row for the state x held with u (after a reset or assignment)."""
        nx = x.size
        b = self.current.b
        y = np.zeros(nx + 11 + b.size)
        y[:nx] = x
        y[nx:nx + 3] = _quat_to_euler(x[3:7])
        y[nx + 3:nx + 9] = applied_tau(x, u, self._P)
        y[nx + 9:nx + 9 + b.size] = b
        return y

    def reset(self, position=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), nu=(0.0,) * 6,
              t: float = 0.0) -> None:
        x = np.zeros(13 + self._n_thr)
        x[0:3] = position
        x[3:7] = _quat_from_euler(*(float(a) for a in np.asarray(euler, dtype=float)))
        x[7:13] = nu
        self._t0 = float(t)
        self._k = 0
        self.t = self._t0
        self._u = np.zeros(self.n_u)
        self.x = x

    def step(self, u: np.ndarray) -> None:
        """Advance one step of dt with command u held (read the truth from ``state``)."""
        self.advance(u, 1)

    def advance(self, u: np.ndarray, n: int) -> np.ndarray:
        """Advance up to n steps of dt with command u held, in one compiled call, bit for bit
        n calls of ``step``; returns their output rows (m, ...) [x | euler | tau | b | status |
        load], m <= n: fewer when the current's block of unit normals ends first (the next
        call draws the next block, as ``step`` would at that step) or when a step after the
        first diverged (the rows before it are applied; the next call raises there). The
        first step's bad command (ValueError) or divergence (PlantDiverged) raises, nothing
        applied. ``steps_until`` says how many steps reach a given time."""
        if type(u) is not np.ndarray or u.dtype != np.float64 or not u.flags.c_contiguous:
            u = np.ascontiguousarray(u, dtype=float)
        if u.shape != (self.n_u,):
            raise ValueError(f"command must have {self.n_u} elements, got shape {u.shape}")
        if self._masked:
            u = u * self._mask                         # failed thrusters give no force
        elif not u.flags.writeable:
            u = u.copy()                               # one compiled signature (writeable arrays)
        cur = self.current
        gm = cur._gm
        if cur._idle:
            coefs, noise, k = _NO_GM, _NO_NOISE, 0
        else:
            coefs = gm.kernel_coefficients(self.dt)
            noise, k = gm.take_noise()
            n = min(n, len(noise) - k)
        bat = self.battery
        if bat is not self._P_battery:                 # a battery swapped in: repack its load
            self._P = pack_params(self.model, self.ideal, bat)
            self._P_battery = bat
        x = self._x
        Y = plant_kernel(x, u, gm.b, cur.velocity_ned, noise, k, coefs, self._P, self.dt, False, n)
        nx = x.size
        nb = gm.b.size
        m = Y.shape[0]
        status = Y[m - 1, nx + 9 + nb]
        if status != STATUS_OK:
            if status == STATUS_BAD_COMMAND:
                raise ValueError("command contains NaN or inf")
            if m == 1:
                raise PlantDiverged(f"plant state became non-finite at t = {self.t + self.dt:.3f} s "
                                    f"(command {u})")
            Y = Y[:m - 1]                              # the steps before it; the next call raises
            m -= 1
        y = Y[m - 1]
        self._x = y[:nx]
        self._y = y
        self._u = u                 # as applied (masked); plant_step rejected a non-finite u
        if bat is not None:
            bat.step_powers(Y[:, nx + 10 + nb].tolist(), self.dt)   # the thrust applied (module doc)
        if not cur._idle:
            gm.commit_steps(m, Y[m - 1, nx + 9:nx + 9 + nb])
        self._k += m
        self.t = self._t0 + self._k * self.dt     # no accumulated round-off
        return Y

    def states(self, Y: np.ndarray) -> list[PlantState]:
        """The truth after each of the last steps, from their rows (``advance``'s Y): what
        ``state`` said after each."""
        nx = self._x.size
        nb = self.current.b.size
        return [_truth(t, y, nx, y[nx + 9:nx + 9 + nb])
                for t, y in zip(self.times(Y.shape[0]).tolist(), Y.copy())]

    def truth_rows(self, Y: np.ndarray) -> dict[str, np.ndarray]:
        """The truth after each of the last steps as columns of their rows (``advance``'s Y,
        or several of them stacked, which the caller owns): t (m,), the times of the last m
        steps, and the (m, k) fields of ``PlantState``; row j is what ``states(Y)[j]`` holds."""
        nx = self._x.size
        nb = self.current.b.size
        return {"t": self.times(Y.shape[0]),
                "position": Y[:, 0:3], "quaternion": Y[:, 3:7],
                "euler": Y[:, nx:nx + 3], "nu": Y[:, 7:13], "thrust": Y[:, 13:nx],
                "tau": Y[:, nx + 3:nx + 9], "b": Y[:, nx + 9:nx + 9 + nb]}

    def times(self, m: int) -> np.ndarray:
        """The plant times after each of the last m steps (as ``t`` was after each): t0 + k dt,
        on floats (the same operations as on ``np.arange``, without its three array calls)."""
        t0, dt = self._t0, self.dt
        return np.array([t0 + k * dt for k in range(self._k - m + 1, self._k + 1)])

    def steps_until(self, t_next: float, tol: float = 1e-9) -> int:
        """Steps from now until the first plant time t_k with t_k + tol >= t_next (at least
        1; a large number when t_next is inf)."""
        if not t_next < math.inf:
            return 1 << 30
        j = max(1, int(math.ceil((t_next - tol - self.t) / self.dt)) - 1)
        while self._t0 + (self._k + j) * self.dt + tol < t_next:
            j += 1
        while j > 1 and self._t0 + (self._k + j - 1) * self.dt + tol >= t_next:
            j -= 1
        return j

    @property
    def state(self) -> PlantState:
        """The truth now: fresh arrays (one copy of the step's output row, cut up)."""
        y = self._y.copy()
        nx = self._x.size
        b = self.current.b
        return _truth(self.t, y, nx, y[nx + 9:nx + 9 + b.size] if b.base is self._y else b.copy())


def _truth(t: float, y: np.ndarray, nx: int, b: np.ndarray) -> PlantState:
    """The PlantState of an output row y (owned by the caller) and the bias b."""
    return PlantState(t, y[0:3], y[3:7], y[nx:nx + 3], y[7:13], y[13:nx], y[nx + 3:nx + 9], b)


def _quat_from_euler(phi: float, theta: float, psi: float) -> list[float]:
    """auv.vehicle.kinematics.quat_from_euler on floats (the same arithmetic)."""
    cf, sf = math.cos(0.5 * phi), math.sin(0.5 * phi)
    ct, st = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cp, sp = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return [cf * ct * cp + sf * st * sp, sf * ct * cp - cf * st * sp,
            cf * st * cp + sf * ct * sp, cf * ct * sp - sf * st * cp]


def _quat_to_euler(q) -> list[float]:
    """auv.vehicle.kinematics.quat_to_euler on floats (the same arithmetic)."""
    q0, q1, q2, q3 = (float(v) for v in q)
    s = 2 * (q0 * q2 - q1 * q3)
    return [math.atan2(2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)),
            math.asin(max(-1.0, min(1.0, s))),
            math.atan2(2 * (q1 * q2 + q0 * q3), 1 - 2 * (q2 * q2 + q3 * q3))]
