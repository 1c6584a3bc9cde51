"""The plant integrator: energy balance, quaternion vs Euler integration, looping, actuators, current."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plant_sim import CurrentConfig, Plant, simulate
from auv.vehicle.kinematics import J
from auv.vehicle.model import VehicleModel
from auv.vehicle.processes import GaussMarkov


def _no_restoring(params):
    return dataclasses.replace(params, B=params.W, r_b=params.r_g.copy())


def test_passivity_energy_balance(mares_params):
    """tau = 0, b = 0, W = B, CB on CG: H = 1/2 nu^T M nu never increases and
    H(0) - H(T) equals the dissipated energy int nu^T D nu dt within 1 %."""
    model = VehicleModel(_no_restoring(mares_params))
    plant = Plant(model, dt=0.005, actuator="ideal")
    plant.reset(position=(0, 0, 20), nu=(1.2, 0.3, -0.4, 0.5, 0.2, -0.3))   # deep: no surface
    res = simulate(plant, 20.0, np.zeros(6))
    H = 0.5 * np.einsum("ni,ij,nj->n", res.nu, model.M, res.nu)
    assert np.all(np.diff(H) <= 1e-12)
    P = np.array([nu @ model.D(nu) @ nu for nu in res.nu])
    dissipated = np.trapezoid(P, res.t)
    assert H[0] - H[-1] > 0.5 * H[0]            # a real decay, not a trivially flat run
    assert (H[0] - H[-1]) == pytest.approx(dissipated, rel=0.01)


def test_quaternion_plant_agrees_with_euler_integration(mares):
    """Mild manoeuvre (|pitch| < 30 deg): the quaternion RK4 plant and an adaptive Euler-angle
    integration of eta_dot = J(eta) nu, nu_dot of eq 2.15 give the same trajectory.
    Slow on purpose: above about 0.2 m/s the open-loop MARES model is pitch-unstable (Munk
    moment 39.5 u w N m against a restoring z_b B = 1.38 N m/rad), see the README."""
    tau = np.array([0.12, 0.05, 0.3, 0.0, 0.1, 0.08])
    eta0 = np.array([0.0, 0.0, 5.0, 0.1, -0.3, 0.3])
    plant = Plant(mares, dt=0.005, actuator="ideal")
    plant.reset(position=eta0[:3], euler=eta0[3:])
    res = simulate(plant, 20.0, tau)

    def f(t, x):
        eta, nu = x[:6], x[6:]
        return np.concatenate([J(eta) @ nu, mares.nu_dot(eta, nu, tau)])

    from scipy.integrate import solve_ivp       # here: collection would import it in every worker
    sol = solve_ivp(f, (0, 20.0), np.concatenate([eta0, np.zeros(6)]), rtol=1e-9, atol=1e-11,
                    t_eval=res.t[::200])
    assert np.abs(sol.y[4]).max() < np.radians(30)
    assert np.abs(res.position[::200] - sol.y[:3].T).max() < 1e-4
    assert np.abs(res.euler[::200] - sol.y[3:6].T).max() < 1e-5
    assert np.abs(res.nu[::200] - sol.y[6:].T).max() < 1e-5
    assert np.linalg.norm(res.position[-1] - res.position[0]) > 0.5   # it did move
    assert np.ptp(res.euler[:, 2]) > 0.5                               # and turned


def test_looping_through_pitch_90_deg(mares):
    """A pitch loop: no NaN, unit quaternion, and the attitude goes through theta = 90 deg,
    where the Euler-angle model (J2) is singular."""
    plant = Plant(mares, dt=0.005, actuator="ideal")
    plant.reset(position=(0, 0, 20), nu=(1.0, 0, 0, 0, 0, 0))
    res = simulate(plant, 12.0, np.array([30.0, 0, 0, 0, 12.0, 0]))
    assert np.all(np.isfinite(res.position)) and np.all(np.isfinite(res.nu))
    assert np.abs(np.linalg.norm(res.quaternion, axis=1) - 1).max() < 1e-12
    assert np.degrees(res.euler[:, 1]).max() > 89.0
    # the body went past vertical: the body x axis points backwards (R[0,0] < 0) at some time
    q0, q1, q2, q3 = res.quaternion.T
    assert (1 - 2 * (q2 ** 2 + q3 ** 2)).min() < -0.5


def test_thrusters_saturate_and_lag(mares):
    """Each thruster force follows the first-order lag towards its *saturated* command,
    f(t) = sat(u) (1 - e^{-t/T}); the applied force is tau = B_T f, worked out here by hand from
    the MARES layout (tails at y = -+0.11 m along x, verticals at x = +-0.5 m along z)."""
    thr = mares.params.thrusters
    plant = Plant(mares, dt=0.005)
    res = simulate(plant, 1.0, np.array([100.0, -100.0, 10.0, 0.0]))
    assert (thr.f_max, thr.f_min, thr.time_constant) == (51.0, -40.0, 0.1)   # the values used below
    lag = 1.0 - np.exp(-res.t / 0.1)
    # saturate, then lag (lag-then-clip would reach 51 N after 0.07 s, not ~63 % of it at T)
    assert np.allclose(res.thrust, np.outer(lag, [51.0, -40.0, 10.0, 0.0]), rtol=1e-6, atol=1e-9)
    i_tau = int(round(thr.time_constant / plant.dt))
    assert res.thrust[i_tau, 2] == pytest.approx(10.0 * (1 - np.exp(-1)), rel=1e-3)  # 63 % at T
    #                 X = f1 + f2   Y  Z = f3 + f4  K  M = -0.5 f3 + 0.5 f4  N = 0.11 (f1 - f2)
    tau_hand = np.array([51.0 - 40.0, 0.0, 10.0, 0.0, -0.5 * 10.0, 0.11 * (51.0 + 40.0)])
    assert np.allclose(res.tau, np.outer(lag, tau_hand), rtol=1e-6, atol=1e-9)


def test_thruster_configuration_matrix(mares):
    B_T = mares.params.thrusters.B_T
    f = np.array([10.0, 20.0, 5.0, -5.0])
    tau = B_T @ f
    assert tau[0] == pytest.approx(30.0)                 # surge
    assert tau[5] == pytest.approx(0.11 * 10 - 0.11 * 20)  # yaw: starboard thrust turns to port
    assert tau[2] == pytest.approx(0.0)                  # heave cancels
    assert tau[4] == pytest.approx(-0.5 * 5 - 0.5 * 5)   # fore down + aft up = nose down
    assert np.allclose(B_T @ mares.params.thrusters.allocate(tau), tau)


def test_bad_command_is_rejected_without_changing_state(mares):
    plant = Plant(mares)
    plant.step(np.array([10.0, 10.0, 0, 0]))
    x = plant.x.copy()
    with pytest.raises(ValueError, match="NaN"):
        plant.step(np.array([np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match="4 elements"):
        plant.step(np.zeros(6))
    assert np.array_equal(plant.x, x)


def test_constant_current_carries_the_vehicle(mares):
    """Relative-velocity form: an unpowered, neutral vehicle ends up moving with the water."""
    vc = np.array([0.3, -0.2, 0.0])
    cur = dataclasses.replace(CurrentConfig.none(), velocity_ned=vc)
    plant = Plant(mares, dt=0.01, actuator="ideal", current=cur)
    res = simulate(plant, 300.0, np.zeros(6))
    v_ned = np.diff(res.position[-101:], axis=0).mean(axis=0) / 0.01
    assert np.allclose(v_ned, vc, atol=0.02)


def test_gauss_markov_bias_statistics_and_seed():
    T, B = np.full(3, 5.0), np.array([0.2, 0.4, 0.0])
    gm = GaussMarkov(T, B, np.random.default_rng(3))
    xs = np.array([gm.step(0.05).copy() for _ in range(60000)])
    sigma = B * np.sqrt(T / 2)
    assert np.allclose(xs[1000:].std(axis=0), sigma, rtol=0.1, atol=1e-12)
    lag = int(5.0 / 0.05)                                     # autocorrelation e^-1 at tau = T
    x = xs[1000:, 1]
    rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert rho == pytest.approx(np.exp(-1), abs=0.1)
    gm2 = GaussMarkov(T, B, np.random.default_rng(3))
    assert np.array_equal(gm2.step(0.05), xs[0])


def test_current_bias_without_noise_decays_with_T(mares):
    """B = 0, b0 != 0: eq 2.16 reduces to b_dot = -b / T, so b(t) = b0 e^{-t/T} (it used to stay
    at b0 because the process was only stepped when B had a non-zero entry)."""
    T = np.array([5.0, 10.0, 20.0, 1.0, 1.0, 40.0])
    b0 = np.array([3.0, -2.0, 1.0, 0.0, 0.0, 0.5])
    cur = CurrentConfig(T=T, B=np.zeros(6), b0=b0, b_max=np.full(6, 1e9), velocity_ned=np.zeros(3))
    res = simulate(Plant(mares, dt=0.005, actuator="ideal", current=cur, seed=1), 20.0, np.zeros(6))
    expected = b0 * np.exp(-res.t[:, None] / T)
    assert np.allclose(res.b, expected, rtol=1e-6, atol=1e-12)
    assert res.b[-1, 0] == pytest.approx(3.0 * np.exp(-4.0), rel=1e-6)     # 4 time constants
    still = simulate(Plant(mares, dt=0.005, actuator="ideal", current=CurrentConfig.none()), 1.0,
                     np.zeros(6))
    assert np.all(still.b == 0.0)                                          # no bias: none appears


def test_plant_current_bias_is_seeded_and_clamped(mares):
    cur = CurrentConfig(T=np.full(6, 10.0), B=np.array([2.0, 2.0, 1.0, 0, 0, 0]),
                        b0=np.zeros(6), b_max=np.array([1.0, 1.0, 1.0, 0, 0, 0]),
                        velocity_ned=np.zeros(3))
    runs = []
    for _ in range(2):
        plant = Plant(mares, actuator="ideal", current=cur, seed=11)
        runs.append(simulate(plant, 30.0, np.zeros(6)))
    assert np.array_equal(runs[0].b, runs[1].b)
    assert np.array_equal(runs[0].position, runs[1].position)
    assert np.abs(runs[0].b[:, :3]).max() == pytest.approx(1.0)
    assert np.all(runs[0].b[:, 3:] == 0)
    assert np.abs(runs[0].position[-1, :2]).max() > 0.1      # the bias pushed the vehicle


def test_a_command_that_does_not_read_the_truth_gets_none_and_the_same_run(mares):
    """``command_truth=False`` (the in-process output-feedback autopilot): the command is given
    None instead of a truth made for nothing, and the run is the same, bit for bit."""
    seen = {True: [], False: []}
    runs = {}
    for flag in (True, False):
        plant = Plant(mares, dt=0.005)
        plant.reset(position=(0.0, 0.0, 5.0))

        def command(t, truth, flag=flag):
            seen[flag].append(truth)
            return np.array([20.0, 20.0, 2.0 * np.sin(t), -2.0 * np.sin(t)])
        runs[flag] = simulate(plant, 4.0, command, control_dt=0.02, command_truth=flag)
    assert len(seen[True]) == len(seen[False]) == 200
    assert all(s is None for s in seen[False]) and all(s is not None for s in seen[True])
    for name in ("t", "position", "quaternion", "nu", "thrust", "tau", "u", "b"):
        assert getattr(runs[True], name).tobytes() == getattr(runs[False], name).tobytes(), name
