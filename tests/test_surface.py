"""The sea surface in the plant: the immersed fraction of the hull, floating, breaching, falling
back, the current's push fading out of the water, the deep-water dynamics unchanged, and the
depth sensor in air. Real plant (numba RK4), no mocks."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant_sim import CurrentConfig, Plant, simulate
from plant_sim.integrator import applied_tau, pack_params, plant_deriv, rk4_step
from plant_sim.plant import PlantDiverged
from sensors import DepthSensor
from tests.conftest import MARES
from auv.vehicle.config import ConfigError, load_yaml
from auv.vehicle.dynamics import (body_accel, immersed_fraction, matvec, solve, surface_body_accel,
                              waterline_breadth_sq)
from auv.vehicle.kinematics import J2, quat_dot, quat_from_euler, quat_to_euler, quat_to_R
from auv.vehicle.messages import PlantState
from auv.vehicle.model import VehicleModel, vehicle_from_dict

G = 9.81


def _d(params) -> float:
    return params.hull_diameter


def _steady_bias(b) -> CurrentConfig:
    """A bias that stays at b: no noise, time constants of 1e12 s (eq 2.16 decays as e^-t/T)."""
    return CurrentConfig(T=np.full(6, 1e12), B=np.zeros(6), b0=np.asarray(b, dtype=float),
                         b_max=np.full(6, 1e9), velocity_ned=np.zeros(3))


def _z_float(d: float, W: float, B: float) -> float:
    """The depth at which f(z) B = W (one root in the band |z| < d/2 for W < B)."""
    from scipy.optimize import brentq           # here: collection would import it in every worker
    return brentq(lambda z: immersed_fraction(z, d) * B - W, -0.5 * d, 0.5 * d, xtol=1e-12)


# --- the immersed fraction ----------------------------------------------------------------
def test_mares_hull_is_read_from_the_vehicle_file(mares_params):
    assert (mares_params.hull_length, mares_params.hull_diameter) == (1.5, 0.2)
    data = load_yaml(MARES)
    for hull, msg in (({"length": 1.5}, "v.yaml: hull.diameter: missing key"),
                      ({"length": 1.5, "diameter": -0.2}, "hull.diameter: must be > 0 (m)"),
                      ({"length": 0.1, "diameter": 0.2}, "hull.diameter: must not exceed"),
                      ({"length": 1.5, "diameter": 0.2, "draft": 1}, "hull.draft: unknown key")):
        with pytest.raises(ConfigError, match=msg.replace("(", r"\(").replace(")", r"\)")):
            vehicle_from_dict({**data, "hull": hull}, "v.yaml")


def test_immersed_fraction_ends_middle_monotone_continuous_and_is_the_segment_area():
    d = 0.2
    assert immersed_fraction(0.1, d) == 1.0 and immersed_fraction(25.0, d) == 1.0
    assert immersed_fraction(-0.1, d) == 0.0 and immersed_fraction(-3.0, d) == 0.0
    assert immersed_fraction(0.0, d) == pytest.approx(0.5, abs=1e-15)
    z = np.linspace(-0.15, 0.15, 30001)                     # 10 um steps across the band
    f = np.array([immersed_fraction(zi, d) for zi in z])
    assert np.all(np.diff(f) >= 0.0)                         # monotone
    inside = (z > -0.1 + 1e-4) & (z < 0.1 - 1e-4)
    assert np.all(np.diff(f)[inside[1:]] > 0.0)              # strictly, inside the band
    # continuous: no step larger than the steepest slope (4 / (pi d), at z = 0) allows
    assert np.abs(np.diff(f)).max() <= 4.0 / (math.pi * d) * (z[1] - z[0]) * (1 + 1e-9)
    assert np.array_equal(f[z <= -0.1], np.zeros(np.sum(z <= -0.1)))
    # independent check: the segment area is the integral of the waterline chord 2 sqrt(h(d-h))
    for zi in (-0.09, -0.05, -0.013, 0.0, 0.031, 0.07, 0.099):
        h = zi + 0.5 * d
        from scipy.integrate import quad        # (not at collection: every worker would import scipy.integrate)
        area = quad(lambda s: 2.0 * math.sqrt(s * (d - s)), 0.0, h)[0]
        assert immersed_fraction(zi, d) == pytest.approx(area / (math.pi * d * d / 4), abs=1e-10)
        eps = 1e-7                                           # df/dz = chord / area
        slope = (immersed_fraction(zi + eps, d) - immersed_fraction(zi - eps, d)) / (2 * eps)
        chord = d * math.sqrt(waterline_breadth_sq(zi, d))
        assert slope == pytest.approx(chord / (math.pi * d * d / 4), rel=1e-5)
    assert waterline_breadth_sq(0.0, d) == 1.0
    assert waterline_breadth_sq(0.1, d) == waterline_breadth_sq(-0.1, d) == 0.0


# --- floating, breaching, falling, the current ----------------------------------------------
def test_positively_buoyant_vehicle_released_at_2_m_floats_at_its_waterline(mares_params):
    """B = 1.01 W, no thrust: it rises, breaches, and after 120 s floats still at the depth where
    f(z) B = W (6.5 mm of hull out of the water, z = +0.0935 m)."""
    p = dataclasses.replace(mares_params, B=1.01 * mares_params.W)
    d = _d(p)
    plant = Plant(VehicleModel(p), dt=0.005)
    plant.reset(position=(0.0, 0.0, 2.0))
    res = simulate(plant, 120.0, np.zeros(4))
    z, w = res.position[:, 2], res.nu[:, 2]
    z_eq = _z_float(d, p.W, p.B)
    assert 0.09 < z_eq < 0.1                                 # just under the top of the hull
    assert z.min() < z_eq - 0.02                             # it did rise through the waterline
    assert z.min() > -0.5 * d                                # and never left the water
    assert abs(z[-1] - z_eq) < 0.01                          # measured: 1e-4 m
    last = res.t > res.t[-1] - 10.0
    assert np.abs(w[last]).max() < 0.01                      # at rest; measured: 6e-4 m/s
    assert np.ptp(z[last]) < 0.005                           # measured: 5e-5 m
    assert immersed_fraction(z[-1], d) * p.B == pytest.approx(p.W, rel=2e-3)


def test_full_upward_thrust_from_10_m_breaches_less_than_a_hull_length_and_falls_back(mares_params):
    """Both vertical thrusters at full reverse thrust (direction [0, 0, 1], down: reverse is up),
    neutral buoyancy: it climbs at about 2.6 m/s, breaches (top of the arc measured: z = -0.375 m),
    falls back under W - 80 N and stays in the water."""
    p = mares_params
    thr = p.thrusters
    u = np.zeros(thr.n)
    vertical = [i for i in range(thr.n) if abs(thr.B_T[2, i]) > 0.99]
    assert len(vertical) == 2 and all(thr.B_T[2, i] > 0 for i in vertical)   # +thrust pushes down
    u[vertical] = thr.f_min                                  # full reverse: up
    assert (thr.B_T @ u)[2] == pytest.approx(-80.0)
    d = _d(p)
    runs = {}
    for dt in (0.005, 0.001):
        plant = Plant(VehicleModel(p), dt=dt)
        plant.reset(position=(0.0, 0.0, 10.0))
        runs[dt] = simulate(plant, 60.0 if dt == 0.005 else 8.0, u)
    res = runs[0.005]
    z = res.position[:, 2]
    i_top = int(z.argmin())
    assert z.min() < -0.5 * d                                # the hull left the water
    assert z.min() > -p.hull_length                          # by less than a hull length
    after = res.t > res.t[i_top] + 3.0
    assert np.all(z[after] > -0.5 * d) and z[-1] > -0.5 * d  # back in the water, and stays there
    assert np.all(np.isfinite(res.nu))
    # no chatter across the surface: 5 ms and 1 ms steps give the same arc
    fine = runs[0.001]
    tg = np.arange(0.0, 7.0, 0.005)
    dz = np.interp(tg, res.t, z) - np.interp(tg, fine.t, fine.position[:, 2])
    assert np.abs(dz).max() < 1e-3                           # measured: 2e-4 m
    assert fine.position[:, 2].min() == pytest.approx(z.min(), abs=5e-4)   # measured: 4e-5 m


def test_in_air_the_vehicle_falls_under_gravity(mares_params):
    """Out of the water (z < -d/2): no buoyancy, no added mass, only the air's drag; from rest it
    falls z = z0 + g t^2 / 2."""
    plant = Plant(VehicleModel(mares_params), dt=0.005, actuator="ideal")
    plant.reset(position=(0.0, 0.0, -1.0))
    res = simulate(plant, 0.3, np.zeros(6))
    t = res.t
    assert res.position[-1, 2] < -0.5 * mares_params.hull_diameter   # still in the air
    assert np.abs(res.position[:, 2] - (-1.0 + 0.5 * G * t ** 2)).max() < 1e-3
    assert res.nu[-1, 2] == pytest.approx(G * t[-1], rel=2e-3)


def test_a_steady_upward_bias_cannot_lift_the_vehicle_out_of_the_water(mares_params):
    """Neutral buoyancy and b[2] = -2 N (up) for ever: it rises to the surface and floats where
    W = f (B + 2 N): the bias pushes only on the wet hull, so it never flies."""
    p = mares_params
    d = _d(p)
    plant = Plant(VehicleModel(p), dt=0.005, current=_steady_bias([0, 0, -2.0, 0, 0, 0]))
    plant.reset(position=(0.0, 0.0, 5.0))
    res = simulate(plant, 120.0, np.zeros(4))
    z = res.position[:, 2]
    assert res.b[-1, 2] == pytest.approx(-2.0, abs=1e-6)     # the bias was there all along
    assert z.min() < 0.5 * d                                 # it reached the surface
    assert z.min() > -0.5 * d                                # and never got out of the water
    z_eq = _z_float(d, p.W, p.B + 2.0)
    assert abs(z[-1] - z_eq) < 0.01


# --- the deep-water path is the one it always was -------------------------------------------
def _old_plant_deriv(x, u, b, V_c, model: VehicleModel, P):
    """plant_deriv as it was before the surface (eq 2.15 everywhere), from the same kernels."""
    q = x[3:7] / np.sqrt(np.sum(x[3:7] ** 2))
    nu = x[7:13]
    R = quat_to_R(q)
    dx = np.zeros(x.shape[0])
    dx[0:3] = matvec(R, nu[:3])
    dx[3:7] = quat_dot(q, nu[3:])
    tau = applied_tau(x, u, P)
    if P[148] == 0.0 and P[151] > 0.0:
        dx[13:] = (np.minimum(np.maximum(u, P[149]), P[150]) - x[13:]) / P[151]
    RT = np.ascontiguousarray(R.T)
    tau[:3] += matvec(RT, b[:3])
    if np.any(b[3:] != 0.0):
        tau[3:] += matvec(np.ascontiguousarray(J2(quat_to_euler(q)).T), b[3:])
    nu_c = matvec(RT, V_c)
    dx[7:13] = body_accel(model.M_inv, model.M_RB, model.M_A, model.params.D_derivs, model.WB,
                          model.rW, np.ascontiguousarray(R[2]), nu, tau, nu_c)
    return dx


@pytest.mark.parametrize("ideal", [False, True])
def test_fully_submerged_derivative_and_steps_are_bit_identical_to_eq_2_15(mares, ideal):
    rng = np.random.default_rng(7)
    P = pack_params(mares, ideal)
    n_u = 6 if ideal else mares.params.thrusters.n
    d = mares.params.hull_diameter
    for z in (0.5 * d, 0.5 * d + 1e-12, 0.3, 20.0, 400.0):   # from the bottom of the band down
        for _ in range(20):
            x = np.zeros(13 + (0 if ideal else n_u))
            x[0:3] = [rng.normal(0, 10), rng.normal(0, 10), z]
            x[3:7] = quat_from_euler(rng.uniform(-1.2, 1.2, 3))
            x[7:13] = rng.normal(0, 0.5, 6)
            x[13:] = rng.normal(0, 10, x.size - 13)
            u = rng.normal(0, 20, n_u)
            b = rng.normal(0, 2, 6) * (rng.random(6) < 0.7)
            V_c = rng.normal(0, 0.3, 3)
            assert np.array_equal(plant_deriv(x, u, b, V_c, P), _old_plant_deriv(x, u, b, V_c, mares, P))
    # 2 s of RK4 steps at 20 m: the compiled step against RK4 on the old derivative
    x = np.zeros(13 + (0 if ideal else n_u))
    x[2], x[3:7], x[7:13] = 20.0, quat_from_euler(np.array([0.1, -0.2, 0.5])), [0.5, 0.1, -0.1, 0.05, 0, 0.1]
    u, b, V_c, h = rng.normal(0, 20, n_u), np.array([1.0, -2.0, 0.5, 0.1, 0.0, -0.2]), np.array([0.2, 0.1, 0.0]), 0.005
    y = x.copy()
    for _ in range(400):
        x = rk4_step(x, h, u, b, V_c, P)
        k1 = _old_plant_deriv(y, u, b, V_c, mares, P)
        k2 = _old_plant_deriv(y + 0.5 * h * k1, u, b, V_c, mares, P)
        k3 = _old_plant_deriv(y + 0.5 * h * k2, u, b, V_c, mares, P)
        k4 = _old_plant_deriv(y + h * k3, u, b, V_c, mares, P)
        y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        y[3:7] /= np.sqrt(np.sum(y[3:7] ** 2))
        if not ideal and P[151] <= 0.0:
            y[13:] = np.minimum(np.maximum(u, P[149]), P[150])
    assert np.array_equal(x, y) and x[2] > 19.0


def test_surface_dynamics_join_the_deep_dynamics_at_full_immersion(mares):
    """At f = 1 the surface kernel is eq 2.15 (to round-off), so nu_dot is continuous at z = d/2."""
    rng = np.random.default_rng(3)
    p = mares.params
    for _ in range(50):
        r3 = quat_to_R(quat_from_euler(rng.uniform(-1, 1, 3)))[2].copy()
        nu, tau, tau_b = rng.normal(0, 0.5, 6), rng.normal(0, 10, 6), rng.normal(0, 2, 6)
        nu_c = rng.normal(0, 0.3, 3)
        deep = body_accel(mares.M_inv, mares.M_RB, mares.M_A, p.D_derivs, mares.WB, mares.rW,
                          r3, nu, tau + tau_b, nu_c)
        surf = surface_body_accel(1.0, 0.0, mares.M_RB, mares.M_A, p.D_derivs, p.W, p.B,
                                  p.r_g * p.W, p.r_b * p.B, 1e-3, r3, nu, tau, tau_b, nu_c)
        assert np.allclose(surf, deep, rtol=1e-11, atol=1e-12)
    P = pack_params(mares, True)
    x = np.zeros(13)
    x[3:7] = quat_from_euler(np.array([0.05, 0.1, 0.0]))
    x[7:13] = [0.3, 0.0, -0.2, 0.0, 0.05, 0.0]
    a = []
    for z in (0.5 * p.hull_diameter, 0.5 * p.hull_diameter - 1e-9):
        x[2] = z
        a.append(plant_deriv(x, np.zeros(6), np.array([0, 0, -1.0, 0, 0, 0]), np.zeros(3), P))
    assert np.allclose(a[0], a[1], atol=1e-6)


def test_the_surface_solve_and_a_divergence_at_the_surface(mares):
    """M(f) is solved in the step; a blow-up at the surface is PlantDiverged, as at depth."""
    rng = np.random.default_rng(11)
    for f in np.linspace(0.0, 1.0, 11):
        rhs = rng.normal(0, 10, 6)
        M = mares.M_RB + f * mares.M_A
        assert np.allclose(M @ solve(M, rhs), rhs, rtol=1e-12, atol=1e-12)
    for z in (0.0, 20.0):
        plant = Plant(mares, actuator="ideal")
        plant.reset(position=(0.0, 0.0, z))
        with pytest.raises(PlantDiverged):
            for _ in range(10):
                plant.step(np.full(6, 1e300))


# --- the depth sensor ------------------------------------------------------------------------
def _truth(t, z):
    return PlantState(t=t, position=np.array([0.0, 0.0, z]), quaternion=np.array([1.0, 0, 0, 0]),
                      euler=np.zeros(3), nu=np.zeros(6), thrust=np.zeros(0), tau=np.zeros(6),
                      b=np.zeros(6))


def _depths(z, sigma, n=2000, seed=5):
    s = DepthSensor(np.random.default_rng(seed), rate_hz=10.0, noise_sigma=sigma)
    out = []
    for k in range(n):
        out.extend(x.depth for x in s.poll(_truth(0.1 * k, z)))
    return np.array(out)


def test_depth_sensor_never_reads_a_negative_depth():
    air = _depths(-0.5, 0.05)
    assert air.size == 2000 and np.all(air == 0.0)            # in air: atmospheric, 0 m
    at = _depths(0.0, 0.05)                                     # at the surface, noise included
    assert np.all(at >= 0.0)
    assert np.mean(at == 0.0) == pytest.approx(0.5, abs=0.05)   # half the noise draws clamped
    assert at.mean() == pytest.approx(0.05 / math.sqrt(2 * math.pi), rel=0.1)
    deep = _depths(20.0, 0.05)                                  # below: z + noise, as before
    noise = 0.05 * np.random.default_rng(5).standard_normal(2000)
    assert np.array_equal(deep, 20.0 + noise)
