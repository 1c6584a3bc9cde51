"""The vehicle's battery: charge drawn by the thrusters and the hotel load (pure: no I/O, no clock).

Load (electrical power the pack must deliver), per plant step, from the thrust each thruster
really applies (after its lag):

    P = P_hotel + sum_i P_max,i (|T_i| / T_max,i)^1.5

T_max,i is the thruster's limit in the direction it pushes (``f_max`` forward, ``|f_min|``
reverse). The 1.5 power law is actuator-disk momentum theory (ideal power ~ T^1.5 at zero
advance speed), an assumed law, not a thesis result; P_max is a config value per thruster.

Pack: open-circuit voltage OCV(SoC) from a table of (SoC, V) points (linear interpolation,
numpy), internal resistance R. The terminal voltage under a current I is V = OCV - I R, and the
pack delivers P = V I, so

    R I^2 - OCV I + P = 0,    I = 2 P / (OCV + sqrt(OCV^2 - 4 R P))

(the smaller root, the one that tends to P / OCV as R -> 0; written this way it also holds for
R = 0). A load above the pack's maximum power OCV^2 / (4 R) is held at that point
(I = OCV / (2 R), counted in ``n_overload``).

Charge: ``consumed_ah`` grows by I dt / 3600 per step, with I from the mean of the load at the
start and the end of the step (trapezoidal rule on P) at the state of charge at the start.
SoC = 1 - consumed / capacity; an empty pack stays empty (consumed is capped at the capacity:
SoC never goes below 0, the voltage is the table's empty voltage minus I R). ``drain(ah)``
removes charge at once (a scripted event: a cell failure, a pack that was not full).
An empty battery does not stop the thrusters: the plant has no brown-out model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import Section

BATTERY_KEYS = ("capacity_ah", "internal_resistance", "hotel_load", "thruster_max_power", "ocv")


@dataclass(frozen=True)
class BatteryConfig:
    """A pack and its loads (``battery:`` in a vehicle file)."""

    capacity_ah: float                 # Ah
    ocv_soc: np.ndarray                # (k,) state of charge points, 0 .. 1, increasing
    ocv_v: np.ndarray                  # (k,) V, open-circuit voltage at those points
    internal_resistance: float         # ohm, pack
    hotel_load: float                  # W, constant (computers, sensors, modem)
    thruster_max_power: np.ndarray     # (n_thr,) W per thruster at its limit thrust

    def __post_init__(self) -> None:
        for name in ("ocv_soc", "ocv_v", "thruster_max_power"):
            a = np.array(getattr(self, name), dtype=float)
            a.flags.writeable = False
            object.__setattr__(self, name, a)

    @property
    def energy_wh(self) -> float:
        """Nominal energy: capacity x the mean OCV over the charge (the table's integral)."""
        return float(self.capacity_ah * np.trapezoid(self.ocv_v, self.ocv_soc))


def load_battery(sec: Section, n_thr: int) -> BatteryConfig:
    """Parse and check a ``battery:`` section (one ConfigError line naming the key)."""
    sec.check_keys(BATTERY_KEYS)
    cap = sec.number("capacity_ah", "Ah", positive=True)
    R = sec.number("internal_resistance", "ohm", nonneg=True)
    hotel = sec.number("hotel_load", "W", nonneg=True)
    raw = sec.raw("thruster_max_power")
    if isinstance(raw, (int, float)) and not isinstance(raw, bool):
        p = np.full(n_thr, sec.number("thruster_max_power", "W", nonneg=True))
    else:
        p = sec.vector("thruster_max_power", n_thr, "W, one per thruster")
        if np.any(p < 0):
            raise sec.error("thruster_max_power", f"must be >= 0 W, got {p.tolist()}")
    table = sec.raw("ocv")
    if not isinstance(table, list) or len(table) < 2:
        raise sec.error("ocv", "expected a list of at least 2 [state of charge, V] points")
    pts = np.empty((len(table), 2))
    for i, row in enumerate(table):
        if (not isinstance(row, list) or len(row) != 2
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                       for v in row)):
            raise sec.error("ocv", f"point {i}: expected [state of charge, V], got {row!r}")
        pts[i] = row
    soc, v = pts[:, 0], pts[:, 1]
    if soc[0] != 0.0 or soc[-1] != 1.0 or np.any(np.diff(soc) <= 0):
        raise sec.error("ocv", f"the states of charge must increase from 0 to 1, got {soc.tolist()}")
    if np.any(v <= 0) or np.any(np.diff(v) < 0):
        raise sec.error("ocv", f"the voltages must be > 0 and not fall with the charge, got {v.tolist()}")
    return BatteryConfig(cap, soc, v, R, hotel, p)


class Battery:
    """The pack's state (charge drawn) under the thrusters' and the hotel load."""

    def __init__(self, cfg: BatteryConfig, f_max: float, f_min: float) -> None:
        if not (f_max > 0 and f_min <= 0):
            raise ValueError(f"battery: thruster limits must be f_max > 0 >= f_min, got {f_max}, {f_min}")
        self.cfg = cfg
        self._soc_pts, self._v_pts = cfg.ocv_soc, cfg.ocv_v
        self._cap = float(cfg.capacity_ah)
        self._R = float(cfg.internal_resistance)
        self._hotel = float(cfg.hotel_load)
        self._pmax = [float(x) for x in cfg.thruster_max_power]
        self._inv_fwd = 1.0 / float(f_max)
        self._inv_rev = 1.0 / float(-f_min) if f_min < 0 else 0.0   # no reverse thrust: no power
        self.consumed_ah = 0.0          # Ah drawn (and drained) since the start, <= capacity
        self.power = self._hotel        # W, load at the end of the last step
        self.n_overload = 0
        self._seg = (1.0, 0.0, 0.0, 0.0)  # (soc lo, soc hi, V at lo, dV/dsoc): table segment in use

    # -- the pack --------------------------------------------------------------------------
    @property
    def soc(self) -> float:
        """State of charge, 0 .. 1."""
        return 1.0 - self.consumed_ah / self._cap

    def ocv(self, soc: float | None = None) -> float:
        """Open-circuit voltage (V) at ``soc`` (default: now): the table interpolated linearly
        (``np.interp``'s line; the segment found last is kept, as the charge moves slowly)."""
        x = self.soc if soc is None else min(max(float(soc), 0.0), 1.0)
        lo, hi, v0, slope = self._seg
        if not lo <= x <= hi:
            xp, fp = self._soc_pts, self._v_pts
            j = min(max(int(np.searchsorted(xp, x, side="right")) - 1, 0), len(xp) - 2)
            lo, hi, v0 = float(xp[j]), float(xp[j + 1]), float(fp[j])
            slope = (float(fp[j + 1]) - v0) / (hi - lo)
            self._seg = (lo, hi, v0, slope)
        return v0 + slope * (x - lo)

    def current_for(self, P: float, soc: float | None = None) -> float:
        """Current (A) that delivers P (W) at the terminals: the root of P = (OCV - I R) I."""
        E = self.ocv(soc)
        R = self._R
        disc = E * E - 4.0 * R * P
        if disc < 0.0:                          # beyond the maximum power point: held there
            self.n_overload += 1
            return E / (2.0 * R)
        return 2.0 * P / (E + math.sqrt(disc))

    @property
    def current(self) -> float:
        """A drawn now (the last step's load at the present charge)."""
        return self.current_for(self.power)

    @property
    def voltage(self) -> float:
        """Terminal voltage now: OCV(SoC) - I R."""
        return self.ocv() - self.current * self._R

    # -- the loads -------------------------------------------------------------------------
    def load_power(self, thrust) -> float:
        """W: the hotel load plus P_max,i (|T_i| / T_max,i)^1.5 per thruster (module doc)."""
        P = self._hotel
        for T, pm in zip(thrust.tolist() if isinstance(thrust, np.ndarray) else thrust, self._pmax):
            if T != 0.0:
                r = T * self._inv_fwd if T > 0.0 else -T * self._inv_rev
                P += pm * r * math.sqrt(r)            # r^1.5: momentum theory (an assumed law)
        return P

    def step(self, thrust, dt: float) -> None:
        """Advance dt (s) with ``thrust`` (N per thruster, as applied at the end of the step).

        ``load_power`` written out, then ``step_power`` (the same arithmetic;
        tests/test_battery.py checks the two against each other)."""
        P = self._hotel
        for T, pm in zip(thrust.tolist() if isinstance(thrust, np.ndarray) else thrust, self._pmax):
            if T != 0.0:
                r = T * self._inv_fwd if T > 0.0 else -T * self._inv_rev
                P += pm * r * math.sqrt(r)
        self.step_power(P, dt)

    def step_power(self, P: float, dt: float) -> None:
        """Advance dt (s) with the load ``P`` (W) at the end of the step (``load_power`` of the
        thrust then; the plant computes it in its compiled step): ``step_powers`` of one load."""
        self.step_powers((P,), dt)

    def step_powers(self, loads, dt: float) -> None:
        """Advance one step of dt (s) per load (W, at the end of each step; the plant's steps
        of one call): the trapezoidal rule on the load, ``current_for`` written out."""
        cap, R = self._cap, self._R
        power, consumed = self.power, self.consumed_ah
        for P in loads:
            Pm = 0.5 * (power + P)                            # trapezoidal rule on the load
            x = 1.0 - consumed / cap
            lo, hi, v0, slope = self._seg
            E = v0 + slope * (x - lo) if lo <= x <= hi else self.ocv(x)
            disc = E * E - 4.0 * R * Pm
            I = 2.0 * Pm / (E + math.sqrt(disc)) if disc >= 0.0 else self.current_for(Pm, x)
            consumed = min(consumed + I * dt / 3600.0, cap)
            power = P
        self.consumed_ah, self.power = consumed, power

    def drain(self, ah: float) -> None:
        """Remove ``ah`` (>= 0) of charge at once; the pack stops at empty."""
        if not ah >= 0:
            raise ValueError(f"battery: drain must be >= 0 Ah, got {ah}")
        self.consumed_ah = min(self.consumed_ah + float(ah), self._cap)
