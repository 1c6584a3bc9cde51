"""The battery (auv/vehicle/battery.py), its monitor (sensors/power.py), the battery_drain event, the
power message on both buses, and a lockstep run with the monitor on zenoh, bit-identical to
the batch run.

Independent references: an ODE integration (scipy) of the charge with the current found by
fixed-point iteration instead of the closed-form root, the closed-form thruster lag, the
table points themselves, and the same runs without the monitor or the event.
"""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from auv.batch.closed_loop import run_closed_loop
from auv.batch.metrics import closed_loop_metrics
from auv.scenario import load_scenario
from auv.bus import wire
from auv.bus.can_codec import CanCodec, CanReceiver
from auv.scenario.missions import MissionFileError, load_mission
from auv.scenario.missions.scripted import BatteryDrain
from auv.scenario.sensors import parse_sensors
from plant_sim import Plant, simulate
from plant_sim.events import EventError, EventSchedule
from sensors.config import build_sensors, load_sensor_config
from sensors.power import PowerMonitor
from tests.conftest import MARES, ROOT
from auv.vehicle.battery import Battery, BatteryConfig, load_battery
from auv.vehicle.config import ConfigError, Section, load_yaml
from auv.vehicle.messages import PlantState, PowerSample
from auv.vehicle.model import VehicleModel, load_vehicle, vehicle_from_dict

FIELD_SC = ROOT / "configs" / "scenarios" / "field.yaml"
FIELD_SENSORS = ROOT / "configs" / "sensors" / "field.yaml"
SHORT = {"duration": 40.0, "reference": {"t_ramp": 5.0}}


@pytest.fixture(scope="module")
def cfg(mares_params) -> BatteryConfig:
    return mares_params.battery


def battery(cfg: BatteryConfig, **over) -> Battery:
    return Battery(dataclasses.replace(cfg, **over), f_max=51.0, f_min=-40.0)


def _truth(t: float) -> PlantState:
    return PlantState(t=t, position=np.zeros(3), quaternion=np.array([1.0, 0, 0, 0]), euler=np.zeros(3),
                      nu=np.zeros(6), thrust=np.zeros(4), tau=np.zeros(6), b=np.zeros(6))


# -- the model -----------------------------------------------------------------------------
def test_step_powers_is_step_power_in_turn_bit_for_bit(cfg):
    """The plant's block of steps (``step_powers``) leaves the pack as the same loads one
    ``step_power`` at a time: over the whole charge (every OCV segment) and past the maximum
    power point (held there and counted), with a small pack so that it empties."""
    rng = np.random.default_rng(5)
    a, b = battery(cfg, capacity_ah=0.05), battery(cfg, capacity_ah=0.05)
    E0 = float(cfg.ocv_v[-1])
    p_max = E0 ** 2 / (4 * cfg.internal_resistance)
    n = 0
    while a.soc > 0.0 and n < 4000:
        loads = rng.uniform(0.0, 1.3 * p_max, rng.integers(1, 6)).tolist()
        a.step_powers(loads, 0.005)
        for P in loads:
            b.step_power(P, 0.005)
        assert (a.consumed_ah, a.power, a.n_overload) == (b.consumed_ah, b.power, b.n_overload)
        n += 1
    assert a.soc == 0.0 and a.n_overload > 0 and n > 10


def test_shipped_pack_is_about_600_wh_7s_li_ion(cfg):
    assert cfg.capacity_ah == 23.0 and cfg.hotel_load == 25.0
    assert cfg.thruster_max_power.tolist() == [110.0] * 4
    assert (cfg.ocv_v[0], cfg.ocv_v[-1]) == (21.0, 29.4)
    assert float(np.interp(0.5, cfg.ocv_soc, cfg.ocv_v)) == 25.9          # nominal 3.7 V x 7
    assert 580 < cfg.energy_wh < 620, cfg.energy_wh


def test_hotel_load_for_one_hour_matches_an_ode_of_the_current(cfg):
    """Hotel load only: the charge after 1 h (plant steps of 5 ms) against solve_ivp of
    dQ/dt = I(Q) / 3600, I from the fixed point I = P / (OCV(Q) - I R), not the closed form."""
    b = battery(cfg)
    P, R, cap = cfg.hotel_load, cfg.internal_resistance, cfg.capacity_ah
    zero = np.zeros(4)
    for _ in range(int(3600 / 0.005)):
        b.step(zero, 0.005)

    def current(q: float) -> float:
        E = float(np.interp(1.0 - q / cap, cfg.ocv_soc, cfg.ocv_v))
        i = P / E
        for _ in range(50):
            i = P / (E - i * R)
        return i

    from scipy.integrate import solve_ivp       # here: collection would import it in every worker
    ref = solve_ivp(lambda t, q: [current(q[0]) / 3600.0], (0.0, 3600.0), [0.0], rtol=1e-10, atol=1e-12)
    q_ref = float(ref.y[0, -1])
    print(f"1 h at {P:g} W: {b.consumed_ah:.9f} Ah (ODE {q_ref:.9f} Ah, P/V_full {P / 29.4:.6f} Ah)")
    assert abs(b.consumed_ah - q_ref) < 1e-3
    assert abs(b.consumed_ah - q_ref) < 1e-6 * q_ref                      # what it really is
    assert b.voltage * b.current == pytest.approx(P, rel=1e-12)           # P = V I at the terminals
    # with a flat table and no resistance it is P / V exactly
    flat = battery(cfg, ocv_v=np.full(cfg.ocv_v.size, 25.0), internal_resistance=0.0)
    for _ in range(3600):
        flat.step(zero, 1.0)
    assert flat.consumed_ah == pytest.approx(P / 25.0, rel=1e-12)


def test_full_thrust_on_all_four_thrusters_draws_four_p_max_plus_hotel(cfg):
    b = battery(cfg)
    assert b.load_power(np.full(4, 51.0)) == pytest.approx(4 * 110.0 + 25.0)
    assert b.load_power(np.full(4, -40.0)) == pytest.approx(4 * 110.0 + 25.0)   # reverse limit
    assert b.load_power(np.zeros(4)) == 25.0
    half = b.load_power(np.array([25.5, 0.0, -20.0, 0.0]))
    assert half == pytest.approx(25.0 + 2 * 110.0 * 0.5 ** 1.5)
    b.step(np.full(4, 51.0), 0.005)            # the mean of 25 W (start) and 465 W (end)
    I = b.current_for(0.5 * (25.0 + 465.0), soc=1.0)
    assert b.consumed_ah == pytest.approx(I * 0.005 / 3600.0, rel=1e-12)
    assert b.power == pytest.approx(465.0)
    # step's written-out arithmetic is load_power and current_for, over any thrusts
    rng = np.random.default_rng(3)
    for _ in range(200):
        T = rng.uniform(-40.0, 51.0, 4) * (rng.random(4) < 0.8)
        q0, P0, soc0 = b.consumed_ah, b.power, b.soc
        b.step(T, 0.05)
        want = b.current_for(0.5 * (P0 + b.load_power(T)), soc=soc0) * 0.05 / 3600.0
        assert b.consumed_ah - q0 == pytest.approx(want, rel=1e-9)
        assert b.power == b.load_power(T)


def test_open_circuit_voltage_follows_the_table_and_falls_with_the_charge(cfg):
    b = battery(cfg)
    for soc, v in zip(cfg.ocv_soc, cfg.ocv_v):
        b.consumed_ah = (1.0 - soc) * cfg.capacity_ah
        assert b.ocv() == pytest.approx(v, abs=1e-12)
    for s in np.linspace(0.0, 1.0, 401):
        assert b.ocv(s) == pytest.approx(float(np.interp(s, cfg.ocv_soc, cfg.ocv_v)), abs=1e-12)
    b = battery(cfg)
    volts = []
    for k in range(101):                                   # full to empty at the hotel load
        b.consumed_ah = k / 100 * cfg.capacity_ah
        volts.append(b.voltage)
    assert np.all(np.diff(volts) < 0) and 29.3 < volts[0] < 29.4 and 20.9 < volts[-1] < 21.0


def test_terminal_voltage_drops_by_i_r_under_load(cfg):
    b = battery(cfg)
    b.drain(0.5 * cfg.capacity_ah)
    b.power = 465.0
    E, I, R = b.ocv(), b.current, cfg.internal_resistance
    assert E == pytest.approx(25.9)
    assert b.voltage == pytest.approx(E - I * R, abs=1e-12)
    assert b.voltage * I == pytest.approx(465.0, rel=1e-12)
    assert I > 465.0 / E and E - b.voltage == pytest.approx(I * R) and 0.8 < I * R < 1.0
    b.power = 25.0
    assert E - b.voltage < 0.06                                   # light load: almost the OCV


def test_the_pack_stops_at_empty(cfg):
    b = battery(cfg)
    b.drain(0.7 * cfg.capacity_ah)
    b.drain(0.7 * cfg.capacity_ah)
    assert b.consumed_ah == cfg.capacity_ah and b.soc == 0.0
    for _ in range(1000):
        b.step(np.full(4, 51.0), 0.005)
    assert b.consumed_ah == cfg.capacity_ah and b.soc == 0.0
    assert b.ocv() == 21.0 and b.voltage == pytest.approx(21.0 - b.current * cfg.internal_resistance)
    with pytest.raises(ValueError, match="drain"):
        b.drain(-1.0)


def test_the_plant_drains_it_from_the_lagged_applied_thrust(mares):
    """51 N commanded on every thruster from rest: the thrust applied is 51 (1 - exp(-t/T_f)),
    and the charge after 2 s is the integral of the current of that thrust. A failed thruster
    (applied thrust 0) draws nothing."""
    plant = Plant(mares, dt=0.005)
    plant.reset(position=(0.0, 0.0, 20.0))
    simulate(plant, 2.0, np.full(4, 51.0))
    b, cfg = plant.battery, mares.params.battery
    Tf = mares.params.thrusters.time_constant

    def amps(t: float, q: float) -> float:
        f = 51.0 * (1.0 - math.exp(-t / Tf))
        return b.current_for(25.0 + 4 * 110.0 * (f / 51.0) ** 1.5, soc=1.0 - q / cfg.capacity_ah)

    from scipy.integrate import solve_ivp
    ode = solve_ivp(lambda t, q: [amps(t, q[0]) / 3600.0], (0.0, 2.0), [0.0], rtol=1e-10,
                    atol=1e-14, max_step=0.01)
    ref = float(ode.y[0, -1])
    print(f"2 s of full thrust: {b.consumed_ah * 1e3:.5f} mAh (ODE {ref * 1e3:.5f} mAh)")
    assert b.consumed_ah == pytest.approx(ref, rel=2e-5)
    failed = Plant(mares, dt=0.005)
    failed.reset(position=(0.0, 0.0, 20.0))
    failed.thruster_mask = [1.0, 1.0, 0.0, 0.0]
    simulate(failed, 2.0, np.full(4, 51.0))
    half = Plant(mares, dt=0.005)
    half.reset(position=(0.0, 0.0, 20.0))
    simulate(half, 2.0, np.array([51.0, 51.0, 0.0, 0.0]))
    assert failed.battery.consumed_ah == pytest.approx(half.battery.consumed_ah, rel=1e-9)
    assert failed.battery.consumed_ah < 0.6 * b.consumed_ah
    assert Plant(mares, actuator="ideal").battery is None       # no thrusters to draw power


# -- configuration -------------------------------------------------------------------------
def _vehicle_data(**battery) -> dict:
    data = load_yaml(MARES)
    data["battery"] = {**data["battery"], **battery}
    return data


def test_battery_config_errors_name_the_key(tmp_path):
    def err(**bad) -> str:
        with pytest.raises(ConfigError) as exc:
            vehicle_from_dict(_vehicle_data(**bad), "v.yaml")
        assert "\n" not in str(exc.value)
        return str(exc.value)

    data = load_yaml(MARES)
    data["battery"]["capacity_ahh"] = 23.0
    p = tmp_path / "v.yaml"
    import yaml
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"v.yaml: battery.capacity_ahh: unknown key \(did you mean 'capacity_ah'\?\)"):
        load_vehicle(p)
    assert "battery.capacity_ah: must be > 0 (Ah)" in err(capacity_ah=0)
    assert "battery.internal_resistance: must be >= 0" in err(internal_resistance=-0.1)
    assert "battery.thruster_max_power: expected a list of 4 numbers" in err(thruster_max_power=[1, 2])
    assert "battery.ocv: the states of charge must increase from 0 to 1" in err(ocv=[[0, 21], [0.9, 29]])
    assert "battery.ocv: the voltages must be > 0 and not fall" in err(ocv=[[0, 25], [1, 21]])
    assert "battery.ocv: point 1: expected [state of charge, V]" in err(ocv=[[0, 21], "x"])
    one = vehicle_from_dict(_vehicle_data(thruster_max_power=80.0), "v.yaml").battery
    assert one.thruster_max_power.tolist() == [80.0] * 4               # one figure for all
    with pytest.raises(ConfigError, match="v.yaml: battery.hotel: unknown key"):
        load_battery(Section({"hotel": 1}, "v.yaml", "battery"), 4)


def test_a_vehicle_without_a_battery_runs_as_before(mares):
    data = load_yaml(MARES)
    del data["battery"]
    params = vehicle_from_dict(data, "nobat.yaml")
    assert params.battery is None
    plain = Plant(VehicleModel(params), dt=0.005)
    assert plain.battery is None
    plain.reset(position=(0.0, 0.0, 5.0))
    with_bat = Plant(mares, dt=0.005)
    with_bat.reset(position=(0.0, 0.0, 5.0))
    a = simulate(plain, 5.0, np.array([20.0, 10.0, -5.0, 5.0]))
    b = simulate(with_bat, 5.0, np.array([20.0, 10.0, -5.0, 5.0]))
    assert np.array_equal(a.position, b.position) and np.array_equal(a.nu, b.nu)   # no effect
    assert with_bat.battery.consumed_ah > 0
    # the monitor needs a battery: a clear error, not a silent omission
    with pytest.raises(ConfigError, match=r"field.yaml: power: a battery monitor needs the vehicle's battery"):
        build_sensors(load_sensor_config(FIELD_SENSORS), seed=1, battery=plain.battery)
    sensors = build_sensors(parse_sensors(Section({"power": {"enabled": False}}, "x.yaml")), seed=1)
    assert sensors == {}
    with pytest.raises(ConfigError, match=r"x.yaml: power.voltage_sigm: unknown key for power \(did you mean 'voltage_sigma'\?\)"):
        parse_sensors(Section({"power": {"voltage_sigm": 0.1}}, "x.yaml"))


# -- the monitor ---------------------------------------------------------------------------
def test_monitor_rate_latency_and_seeded_noise(cfg):
    b = battery(cfg)
    b.drain(0.25 * cfg.capacity_ah)
    b.power = 200.0
    v_true, i_true = b.voltage, b.current

    def run(seed: int) -> list[PowerSample]:
        mon = build_sensors(load_sensor_config(FIELD_SENSORS), seed, battery=b)["power"]
        assert isinstance(mon, PowerMonitor)
        out = []
        for k in range(1, 100_001):                       # 1000 s at 100 Hz
            out += mon.poll(_truth(k * 0.01))
        return out

    s = run(4)
    assert 1999 <= len(s) <= 2000                           # 2 Hz
    assert all(x.t_avail - x.t_meas == pytest.approx(0.05) for x in s)
    dt = np.diff([x.t_meas for x in s])
    assert s[0].t_meas == 0.01 and np.allclose(dt[1:], 0.5)      # t0 + k / rate, first poll at 0.01
    ev = np.array([x.voltage for x in s]) - v_true
    ei = np.array([x.current for x in s]) - i_true
    print(f"voltage error {ev.mean():+.4f} ± {ev.std():.4f} V, current {ei.mean():+.4f} ± {ei.std():.4f} A")
    assert ev.std() == pytest.approx(0.02, rel=0.1) and abs(ev.mean()) < 0.003
    assert ei.std() == pytest.approx(0.05, rel=0.1) and abs(ei.mean()) < 0.006
    assert all(x.consumed_ah == b.consumed_ah and x.remaining == pytest.approx(0.75) for x in s)
    again, other = run(4), run(5)
    assert [x.voltage for x in again] == [x.voltage for x in s]
    assert [x.voltage for x in other] != [x.voltage for x in s]
    with pytest.raises(ValueError, match="power: current_sigma"):
        PowerMonitor(np.random.default_rng(0), b, current_sigma=-1.0)


def test_adding_the_monitor_changes_no_other_sensor_sample(mares):
    def run(data: dict):
        plant = Plant(mares, dt=0.005)
        plant.reset(position=(0.0, 0.0, 0.1))
        return simulate(plant, 20.0, np.array([20.0, 15.0, 0.0, 0.0]),
                        build_sensors(parse_sensors(Section(data, "field.yaml")), 11, plant.battery)).samples
    data = load_yaml(FIELD_SENSORS)
    a = run({k: v for k, v in data.items() if k != "power"})
    b = run(data)
    assert set(b) == set(a) | {"power"} and len(b["power"]) == 40
    for kind in a:
        assert len(a[kind]) == len(b[kind]) > 0
        assert all(wire.values(x, wire.SPECS[kind]) == wire.values(y, wire.SPECS[kind])
                   and x.t_meas == y.t_meas for x, y in zip(a[kind], b[kind], strict=True)), kind


def test_observers_ignore_power_samples():
    """A PowerSample fed to each observer changes nothing and is not counted as bad."""
    from autopilot.core import MemoryLog, canonical_order
    from autopilot.factory import build_autopilot
    pw = PowerSample(0.5, 0.55, 25.0, 3.0, 0.1, 0.99)
    tau = np.array([5.0, 0, 0, 0, 0, 0])
    for kind in ("fused", "pch", "lyapunov", "ekf"):
        sc = load_scenario(FIELD_SC, {**SHORT, "observer": {"type": kind}})
        obs_a = build_autopilot(sc, MemoryLog()).observer
        obs_b = build_autopilot(sc, MemoryLog()).observer
        ea = obs_a.update(1.0, [], tau)
        eb = obs_b.update(1.0, [pw, dataclasses.replace(pw, t_meas=0.9)], tau)
        assert np.array_equal(ea.eta, eb.eta) and np.array_equal(ea.nu, eb.nu), kind
        assert obs_a.counters() == obs_b.counters(), kind
    later = dataclasses.replace(pw, t_meas=0.2)
    assert canonical_order([pw, later]) == [later, pw]             # "power" has a rank


# -- the event -----------------------------------------------------------------------------
def test_battery_drain_events_are_checked_and_applied_once(mares):
    plant = Plant(mares, dt=0.005)
    for ev, msg in ((BatteryDrain(1.0), "needs either fraction"),
                    (BatteryDrain(1.0, 0.5, 2.0), "not both"),
                    (BatteryDrain(1.0, 1.5), "fraction must be in"),
                    (BatteryDrain(1.0, None, -2.0), "ah must be")):
        with pytest.raises(EventError, match=msg):
            EventSchedule([ev])
    with pytest.raises(EventError, match="the plant has no battery"):
        EventSchedule([BatteryDrain(1.0, 0.5)]).check(Plant(mares, actuator="ideal"), {})
    sched = EventSchedule([BatteryDrain(1.0, 0.25), BatteryDrain(2.0, None, 2.3)])
    sched.check(plant, {})
    simulate(plant, 3.0, np.zeros(4), events=sched)
    assert [(tr.kind, tr.t) for tr in sched.log] == [("battery_drain", 1.0), ("battery_drain", 2.0)]
    assert "0.25 of its capacity" in sched.log[0].what and "2.3 Ah" in sched.log[1].what
    hotel = 25.0 / 29.4 * 3.0 / 3600                                   # ~ what 3 s idle drew
    assert plant.battery.consumed_ah == pytest.approx(0.25 * 23.0 + 2.3 + hotel, rel=1e-3)


def _mission(tmp_path, events: str):
    p = tmp_path / "m.yaml"
    p.write_text(f"scenario: {FIELD_SC}\norigin: {{lat: 41.185, lon: -8.705}}\nduration: 600\n"
                 "waypoints:\n  - {x: 0, y: 0, depth: 5}\nevents:\n" + events)
    return p


def test_battery_drain_in_a_mission_file(tmp_path):
    m = load_mission(_mission(tmp_path, "  - {t: 300.0, type: battery_drain, fraction: 0.5}\n"
                                        "  - {t: 400.0, type: battery_drain, ah: 2}\n"))
    assert m.events_for("plant") == [BatteryDrain(300.0, 0.5), BatteryDrain(400.0, None, 2.0)]
    cases = {
        "  - {t: 300, type: battery_drain, fractoin: 0.5}\n":
            "m.yaml: line 7, events[0].fractoin: unknown key for battery_drain (did you mean 'fraction'?)",
        "  - {t: 300, type: battery_drain, fraction: 0.5, until: 400}\n":
            "m.yaml: line 7, events[0].until: unknown key for battery_drain",
        "  - {t: 300, type: battery_drain}\n":
            "m.yaml: line 7, events[0]: battery_drain needs either fraction (of the capacity) or ah",
        "  - {t: 300, type: battery_drain, fraction: 0.5, ah: 3}\n": "or ah, not both",
        "  - {t: 300, type: battery_drain, fraction: 1.5}\n": "events[0].fraction: must be <= 1",
        "  - {t: 300, type: battery_drain, ah: 0}\n": "events[0].ah: must be > 0 Ah",
        "  - {t: 300, type: battery_drain, ah: 1}\n  - {t: 300, type: battery_drain, ah: 2}\n":
            "events[1]: battery_drain at 300 s overlaps events[0] (at 300 s)",
    }
    for events, expected in cases.items():
        with pytest.raises(MissionFileError) as exc:
            load_mission(_mission(tmp_path, events))
        assert expected in str(exc.value), str(exc.value)


# -- a batch run -----------------------------------------------------------------------------
def test_batch_field_run_remaining_falls_and_the_drain_drops_it_by_its_fraction():
    sc = load_scenario(FIELD_SC, SHORT)
    res = run_closed_loop(sc, events=[BatteryDrain(20.0, 0.5)])
    pw = res.sim.samples["power"]
    t = np.array([s.t_meas for s in pw])
    rem = np.array([s.remaining for s in pw])
    assert len(pw) == 80 and np.all(np.diff(rem) <= 0) and np.all(np.diff(rem[t < 20]) < 0)
    before, after = rem[t < 20.0][-1], rem[t >= 20.0][0]
    between = 0.5 * 465.0 / 24.0 / 3600 / 23.0                 # at most full load for 0.5 s
    print(f"remaining: {before:.5f} before the drain, {after:.5f} after, {rem[-1]:.5f} at the end")
    assert 0.5 <= before - after <= 0.5 + between
    log = res.log
    assert log["battery_remaining"].shape == log["t"].shape
    assert np.all(np.diff(log["battery_remaining"]) <= 0)
    k = np.searchsorted(log["t"], 20.0)
    assert 0.5 <= log["battery_remaining"][k - 1] - log["battery_remaining"][k + 1] <= 0.5 + between
    m = closed_loop_metrics(sc, res)
    assert m["final_battery_remaining"] == log["battery_remaining"][-1]
    assert 0.45 < m["final_battery_remaining"] < 0.5
    assert 23.0 < m["min_battery_voltage"] < 26.0              # 50 % (25.9 V) under load
    assert m["min_battery_voltage"] == pytest.approx(min(s.voltage for s in pw), abs=0.2)
    # the monitor's state of charge is its coulomb count over the capacity
    assert pw[-1].consumed_ah == pytest.approx(23.0 * (1.0 - rem[-1]), rel=1e-12)


# -- the buses -----------------------------------------------------------------------------
def test_zenoh_and_can_codecs_round_trip_a_power_sample():
    msg = PowerSample(123.4567, 0.0, 25.873, 11.25, 3.21987, 0.86)
    c = wire.Codec(vehicle=2, n_thr=4)
    back = c.decode(c.encode(msg, seq=7), t_arrival=9.0, expect="power")
    assert type(back) is PowerSample and back.seq == 7 and back.vehicle == 2 and back.t_avail == 9.0
    assert wire.values(back, wire.SPECS["power"]) == wire.values(msg, wire.SPECS["power"])
    assert back.t_meas == msg.t_meas and wire.key(2, "power") == "auv/2/sensors/power"
    assert wire.VERSION == 3
    for bad in (dataclasses.replace(msg, remaining=1.2), dataclasses.replace(msg, current=-1.0)):
        with pytest.raises(wire.WireError, match="range"):
            c.decode(c.encode(bad, seq=8), 9.0, expect="power")

    got = []

    class Sink:
        def put(self, kind, m):
            got.append(m)

        def reject(self, kind, reason):
            raise AssertionError((kind, reason))

    codec = CanCodec(vehicle=5)
    rx = CanReceiver(codec, Sink(), ["power", "tick"], clock=lambda: 99.0)
    frames = codec.encode(msg, 3)
    assert [fid for fid, _ in frames] == [0x245, 0x245]             # 0x240 + vehicle, 2 parts
    for fid, data in frames:
        rx.feed(fid, data)
    b = got[0]
    assert type(b) is PowerSample and b.seq == 3 and b.vehicle == 5 and b.t_avail == 99.0
    assert abs(b.t_meas - msg.t_meas) <= 5e-5 and abs(b.voltage - msg.voltage) <= 5e-4
    assert abs(b.current - msg.current) <= 5e-3 and abs(b.consumed_ah - msg.consumed_ah) <= 5e-5
    assert abs(b.remaining - msg.remaining) <= 5e-5
    for i, n in enumerate((250, 300, 555)):                          # n_power, modulo 256
        for fid, data in codec.encode(wire.Tick(0.02 * i, i, 0, 0, 0, n_gnss=1, n_power=n), i):
            rx.feed(fid, data)
    assert [m.n_power for m in got[1:]] == [250, 300, 555]
    tick = wire.Tick(0.02, 1, 10, 2, 0, n_gnss=3, n_power=4)
    assert c.decode(c.encode(tick, 1), 0.0, expect="tick").n_power == 4


# -- a lockstep run over zenoh ----------------------------------------------------------------
def test_lockstep_with_the_monitor_and_a_drain_is_bit_identical_to_the_batch_run(tmp_path):
    """The field scenario (the monitor on sensors/power) with a mission's battery_drain: the
    plant process drains as the batch run does, every power sample arrives, the lockstep waits
    for them (n_power), and the run is the batch run to the bit."""
    from auv.hil.launcher import launch
    from tests.test_hil import logs, plant_states
    over = {"duration": 20.0, "reference": {"t_ramp": 5.0}}
    mission = tmp_path / "drain.yaml"
    mission.write_text(f"scenario: {FIELD_SC}\norigin: {{lat: 41.185, lon: -8.705}}\nduration: 20\n"
                       "trajectory: {type: circle, center: [0, 0], radius: 20, depth: 10, v_max: 1.0, t_ramp: 5}\n"
                       "events:\n  - {t: 10.0, type: battery_drain, fraction: 0.4}\n")
    out = tmp_path / "run"
    rcs = launch(FIELD_SC, out, "zenoh", "lockstep", over, timeout=240.0, echo=lambda *_: None,
                 extra_plant=["--mission", str(mission)])
    assert rcs["plant"] == 0 and rcs["autopilot"] == 0, (rcs, (out / "plant.log").read_text()[-2000:])
    pl, al, ps, ast = logs(out)
    sc = load_scenario(FIELD_SC, over)
    res = run_closed_loop(sc, events=load_mission(mission).events_for("plant"))
    assert np.array_equal(pl["x"], plant_states(res))
    assert np.array_equal(al["u_cmd"], res.log["u_cmd"])
    assert np.array_equal(al["est_eta"], res.log["est_eta"])
    assert ast["lockstep_missing"] == 0
    p = ps["sensors"]["power"]
    print(f"power: {p}; battery {ps['battery']}; rx {ast['rx']['power']}")
    assert p["published"] == len(res.sim.samples["power"]) == 40
    assert ast["rx"]["power"]["ok"] == p["published"]
    assert [e["kind"] for e in ps["events"]] == ["battery_drain"]
    assert ps["battery"]["remaining"] == pytest.approx(res.log["battery_remaining"][-1], abs=1e-4)
    assert 0.55 < ps["battery"]["remaining"] < 0.6
    json.dumps(ps)                                                   # plain JSON
