"""Controller laws of chapters 3-5: formulas, Lyapunov/storage properties, guards."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autopilot.control.adaptive import l2_damping, theta_hat_dot
from autopilot.control.backstepping import Backstepping, BacksteppingGains
from autopilot.control.base import ControlOutput, SafeController
from autopilot.control.pch import PCHController, PCHGains
from autopilot.allocation import PriorityAllocator
from autopilot.core import Actuation
from autopilot.control.underactuated import UnderactuatedGains, UnderactuatedPCH
from autopilot.guidance.guidance import LOSGuidance
from autopilot.guidance.los import LineOfSight
from autopilot.guidance import Helix, Reference, SpeedProfile
from plant_sim import CurrentConfig, Plant, simulate
from auv.vehicle.kinematics import J, J1, S
from auv.vehicle.model import VehicleModel

Q6 = np.array([40.0, 40, 40, 20, 60, 60])
DA6 = np.array([40.0, 60, 60, 0.5, 20, 20])


def fixed_ref(eta_d):
    z = np.zeros(6)
    return lambda t: Reference(np.asarray(eta_d, float), z, z, z)


def actuation(model, ctrl):
    """The autopilot's allocation stage for a law on the ideal actuator."""
    thr = model.params.thrusters
    alloc = PriorityAllocator(thr, list(ctrl.actuated)) if ctrl.actuated is not None else None
    return Actuation(thr, True, alloc)


def closed_loop(model, ctrl, ref, duration, eta0, nu0=(0,) * 6, rate=200.0, current=None, plant_model=None,
                dt=0.005):
    plant = Plant(plant_model or model, dt=dt, actuator="ideal", current=current, seed=2)
    plant.reset(position=eta0[:3], euler=eta0[3:], nu=nu0)
    log = []
    act = actuation(model, ctrl)

    def cmd(t, s):
        out = ctrl.step(t, s.eta, s.nu, ref(t), 1.0 / rate)
        u, applied = act.command(out.tau)
        ctrl.applied(applied)
        log.append((t, out.H_s, s.nu.copy(), s.b.copy(), out.tau.copy()))
        return u
    res = simulate(plant, duration, cmd, control_dt=1.0 / rate)
    return res, log


def test_stage1_is_eq_4_44(mares):
    ctrl = PCHController(mares, PCHGains(Q6, DA6))
    eta = np.array([1.0, 2.0, 3.0, 0.1, -0.2, 0.3])
    nu = np.array([0.5, 0.1, 0.0, 0.01, 0.02, 0.03])
    ref = fixed_ref([0.5, 1.5, 3.5, 0.0, 0.0, 0.2])(0.0)
    out = ctrl.step(0.0, eta, nu, ref, 0.02)
    eta_t = eta - ref.eta
    expected = mares.g(eta) - J(eta).T @ (Q6 * eta_t) - DA6 * nu
    assert np.allclose(out.tau, expected)
    assert out.H_s == pytest.approx(0.5 * nu @ mares.M @ nu + 0.5 * eta_t @ (Q6 * eta_t))


def test_stage1_gain_conditions_are_checked():
    with pytest.raises(ValueError, match="C2"):
        PCHGains(np.array([1.0, 1, 1, 0, 1, 1]), DA6)
    with pytest.raises(ValueError, match="C1"):
        PCHGains(Q6, -DA6)


def test_stage1_regulation_H_s_decreases(mares):
    """Set-point (eta_d fixed): H_s is a Lyapunov function, dH_s/dt = -nu^T (D + D_a) nu."""
    ctrl = PCHController(mares, PCHGains(Q6, DA6))
    res, log = closed_loop(mares, ctrl, fixed_ref([5, -3, 12, 0, 0, 1.0]), 40.0,
                           np.array([0, 0, 10, 0.1, 0.05, 0.0]))
    H = np.array([x[1] for x in log])
    assert np.all(np.diff(H) <= 1e-6 * H[0])
    assert H[-1] < 1e-3 * H[0]
    assert np.linalg.norm(res.position[-1] - [5, -3, 12]) < 0.05


def test_tracking_form_keeps_H_s_decreasing_on_a_moving_path(mares):
    traj = Helix((0, 0), 10.0, 10.0, 0.0, SpeedProfile(1.0, 20.0, 100.0))
    lit = PCHController(mares, PCHGains(Q6, DA6, form="literal"))
    trk = PCHController(mares, PCHGains(Q6, DA6, form="tracking"))
    eta0 = np.array([11.0, 0.5, 10.5, 0.0, 0.0, 1.6])           # start off the path
    res_l, _ = closed_loop(mares, lit, traj, 60.0, eta0)
    res_t, log_t = closed_loop(mares, trk, traj, 60.0, eta0)
    H = np.array([x[1] for x in log_t])
    assert np.all(np.diff(H) <= 1e-6 * H[0])                     # a storage function on the path
    err = lambda r: np.linalg.norm(r.position[-1] - traj(60.0).eta[:3])  # noqa: E731
    assert err(res_t) < 0.01
    assert err(res_l) > 0.5                                     # the literal law lags


def test_l2_sign_eq_4_15_vs_printed_eq_4_70(mares):
    """The printed + sign (eq 4.70) injects energy; the - sign of eq 4.15 removes it."""
    y = np.array([0.3, -0.1, 0.2, 0.05, -0.02, 0.01])
    h = Q6 * y
    assert y @ l2_damping(y, 0.5, h, -1.0) < 0 < y @ l2_damping(y, 0.5, h, +1.0)
    ref = fixed_ref([0, 0, 10, 0, 0, 0])
    eta0 = np.array([0.5, 0.0, 10.0, 0.0, 0.0, 0.0])
    good = PCHController(mares, PCHGains(Q6, DA6, gamma=0.5, l2_sign=-1.0))
    bad = PCHController(mares, PCHGains(Q6, DA6, gamma=0.5, l2_sign=+1.0))
    _, lg = closed_loop(mares, good, ref, 20.0, eta0)
    res_b, lb = closed_loop(mares, bad, ref, 20.0, eta0)
    Hg = np.array([x[1] for x in lg])
    Hb = np.array([x[1] for x in lb])
    assert Hg[-1] < 0.01 * Hg[0]
    assert res_b.diverged_at is not None or Hb[-1] > 10 * Hb[0]


def test_l2_dissipation_inequality_holds(mares):
    """Theorem 4.2: H_s(T) - H_s(0) <= int 1/2 (gamma^2 |w|^2 - |z|^2) dt - int nu^T D_s nu dt
    along a disturbed regulation run (w = J^T b, z = nu^T Q_hat nu)."""
    gamma = 0.5
    cur = CurrentConfig(T=np.full(6, 5.0), B=np.array([3.0, 3.0, 2.0, 0, 0, 0]), b0=np.zeros(6),
                        b_max=np.full(6, 50.0), velocity_ned=np.zeros(3))
    ctrl = PCHController(mares, PCHGains(Q6, DA6, gamma=gamma))
    _, log = closed_loop(mares, ctrl, fixed_ref([0, 0, 10, 0, 0, 0]), 30.0,
                         np.array([1.0, -1.0, 10.0, 0, 0, 0.2]), current=cur)
    t = np.array([x[0] for x in log])
    H = np.array([x[1] for x in log])
    nu = np.array([x[2] for x in log])
    b = np.array([x[3] for x in log])
    w2 = np.sum(b[:, :3] ** 2, axis=1)                 # J1^T is orthogonal: |J^T b| = |b|
    z2 = np.einsum("ni,i,ni->n", nu, Q6, nu) ** 2
    supply = np.trapezoid(0.5 * (gamma ** 2 * w2 - z2), t)
    assert w2.max() > 1.0                              # the disturbance was really there
    assert H[-1] - H[0] <= supply


def test_l2_term_is_unstable_under_a_slow_zero_order_hold(mares):
    """Continuous design stable for any gamma; the 50 Hz sampled loop is not for gamma = 0.1
    (roll: h d / M_pp > 2 with d = 1/(2 gamma^2) = 50 and M_pp = 0.164); 200 Hz is."""
    traj = Helix((0, 0), 10.0, 10.0, 0.0, SpeedProfile(1.0, 10.0, 40.0))
    eta0 = np.array([10.0, 0.0, 10.0, 0.01, 0.0, np.pi / 2])
    slow = PCHController(mares, PCHGains(Q6, DA6, form="tracking", gamma=0.1))
    fast = PCHController(mares, PCHGains(Q6, DA6, form="tracking", gamma=0.1))
    res_s, _ = closed_loop(mares, SafeController(slow), traj, 20.0, eta0, rate=50.0)
    res_f, _ = closed_loop(mares, fast, traj, 20.0, eta0, rate=200.0)
    assert res_s.diverged_at is not None or np.abs(res_s.euler[:, 0]).max() > 1.0
    assert res_f.diverged_at is None and np.abs(res_f.euler[:, 0]).max() < 0.05


def test_example_4_1_adaptive_estimates_converge():
    """Example 4.1: x' = A (x + [-(e1+e2), e1]) + phi_2, phi_2 = -theta_hat, theta_hat' =
    (G1 Phi^T Q)^T grad_Hs with Phi^T = Q = G1 = I: theta_hat -> (e1, e2) = (0.2, 0.1)."""
    A = np.array([[0.0, 1.0], [-1.0, -1.0]])
    eps = np.array([0.2, 0.1])
    dH = np.array([-(eps[0] + eps[1]), eps[0]])
    I2 = np.eye(2)

    def f(t, s):
        x, th = s[:2], s[2:]
        xdot = A @ (x + dH) - I2 @ th
        return np.concatenate([xdot, theta_hat_dot(I2, I2, I2, x)])

    from scipy.integrate import solve_ivp       # here: collection would import it in every worker
    sol = solve_ivp(f, (0, 60), [1.0, 1.0, 0.0, 0.0], rtol=1e-9, atol=1e-12)
    assert np.allclose(sol.y[2:, -1], eps, atol=1e-3)
    assert np.allclose(sol.y[:2, -1], 0.0, atol=1e-3)


def test_adaptive_literal_drifts_tracking_stays_bounded(mares_params, mares):
    """Remark 4.4 on a moving path: theta_hat driven by nu (literal) keeps integrating; driven
    by nu_t (tracking form) it stays bounded and tracking is preserved."""
    true = VehicleModel(mares_params.perturbed(drag_scale=1.05))
    traj = Helix((0, 0), 10.0, 10.0, 0.0, SpeedProfile(1.0, 10.0, 200.0))
    eta0 = np.array([10.0, 0.0, 10.0, 0.0, 0.0, np.pi / 2])
    Qa = np.array([20.0, 20, 20, 0.1, 5, 5])
    runs = {}
    for form in ("literal", "tracking"):
        c = PCHController(mares, PCHGains(Q6, DA6, form=form, adaptive_Q=Qa))
        th = []
        res, _ = closed_loop(mares, c, lambda t, c=c, th=th: (th.append(c.theta_hat.copy()), traj(t))[1],
                             100.0, eta0, rate=50.0, plant_model=true)
        runs[form] = (res, np.array(th))
    th_l = runs["literal"][1]
    th_t = runs["tracking"][1]
    half = th_l[len(th_l) // 2:, 0]
    assert abs(th_l[-1, 0]) > 1.4 * abs(half[0]) > 100.0           # keeps integrating ...
    assert np.all(np.diff(np.abs(half)) >= -1e-9)                  # ... monotonically
    assert np.abs(th_t).max() < 1.0
    err_t = np.linalg.norm(runs["tracking"][0].position[-1] - traj(100.0).eta[:3])
    assert err_t < 0.05


def test_underactuated_never_commands_sway_or_roll(mares):
    """The law's tau (before allocation) is eq 5.15 on the actuated rows and exactly zero on sway
    and roll, although the full right-hand side is not zero there; the allocation then gives
    thruster forces that reproduce the actuated rows (and zero on heave in the 3-DOF form)."""
    D_a = np.array([5.0, 0, 40, 0, 30, 30])
    g = UnderactuatedGains(5.0, 50.0, D_a)
    c = UnderactuatedPCH(mares, g)
    traj = Helix((0, 0), 20.0, 25.0, 0.0, SpeedProfile(1.0, 30.0, 300.0))
    eta = np.array([-2.5, 18.7, 24.5, 0.05, -0.05, 3.1])             # ~1.5 m off the helix at t = 50 s
    nu = np.array([0.5, 0.1, 0.0, 0.02, 0.0, 0.01])
    _, desired = LOSGuidance(traj, LineOfSight())(50.0, eta)
    out = c.step(50.0, eta, nu, desired, 0.02)
    assert out.eta_d[3] == pytest.approx(0.05)                      # phi_d = phi
    eta_t = eta - out.eta_d
    eta_t[3:] = (eta_t[3:] + np.pi) % (2 * np.pi) - np.pi
    Q_hat = np.array([5.0, 5, 5, 50, 50, 50])
    full = mares.g(eta) - D_a * nu - J(eta).T @ (Q_hat * eta_t)      # eq 5.15, every row
    act = [0, 2, 4, 5]
    assert abs(full[1]) > 1e-3 and abs(full[3]) > 1e-3              # there is something to drop
    assert np.allclose(out.tau[act], full[act], rtol=1e-12, atol=1e-12)
    assert out.tau[1] == 0.0 and out.tau[3] == 0.0
    thr = mares.params.thrusters
    f = PriorityAllocator(thr, act)(out.tau)
    assert np.all(f < thr.f_max) and np.all(f > thr.f_min)          # unsaturated at this state
    assert np.allclose((thr.B_T @ f)[act], full[act], atol=1e-9)
    f3 = PriorityAllocator(thr, [0, 4, 5])(full)                     # 3-DOF: heave not actuated
    tau3 = thr.B_T @ f3
    assert abs(full[2]) > 1e-3 and tau3[2] == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(tau3[[0, 4, 5]], full[[0, 4, 5]], atol=1e-9)
    with pytest.raises(ValueError, match="eq 5.19"):
        UnderactuatedGains(5.0, 50.0, np.array([5.0, 1.0, 40, 0, 30, 30]))


def test_allocation_keeps_yaw_under_surge_saturation(mares):
    thr = mares.params.thrusters
    alloc = PriorityAllocator(thr, [0, 2, 4, 5])
    f = alloc(np.array([200.0, 0, 0, 0, 0, 5.0]))                  # surge demand far too big
    assert np.all(f <= thr.f_max + 1e-9) and np.all(f >= thr.f_min - 1e-9)
    tau = thr.B_T @ f
    assert tau[5] == pytest.approx(5.0)                              # the yaw moment survives
    assert tau[0] > 50.0                                              # surge as much as fits
    naive = np.clip(thr.allocate(np.array([200.0, 0, 0, 0, 0, 5.0])), thr.f_min, thr.f_max)
    assert (thr.B_T @ naive)[5] == pytest.approx(0.0, abs=1e-9)       # plain clipping loses yaw


def _decoupled(params):
    ma = params.MA_derivs.copy()
    for i, j in [(0, 4), (2, 4), (1, 3), (1, 5)]:
        ma[i, j] = ma[j, i] = 0.0
    return VehicleModel(dataclasses.replace(params, MA_derivs=ma))


def test_backstepping_z1_dynamics_eq_3_11_corrected(mares_params):
    """M1 z1_dot = S(M1 z1) nu2 + Gamma nu2 + g1 u1 + h (the printed eq 3.11 lacks nu2)."""
    m = _decoupled(mares_params)
    traj = Helix((0, 0), 20.0, 2.0, 0.08, SpeedProfile(1.0, 60.0, 800.0))
    k = BacksteppingGains(5.0, np.array([500.0, 1000, 1000]), np.array([10.0, 10]), np.array([-0.2, 0, 0]))
    bs = Backstepping(m, k)
    eta = np.array([19.0, 3.0, 4.0, 0.1, -0.1, 1.8])
    nu = np.array([0.8, 0.1, -0.05, 0.05, 0.03, 0.06])
    tau = np.array([5.0, 0, 0, 0, 1.0, -0.5])
    t, eps = 100.0, 1e-6
    M1 = bs.M1

    def z1(eta, nu, t):
        r = traj(t)
        R = J1(eta[3:])
        return nu[:3] - R.T @ r.eta_dot[:3] + k.k_e * np.linalg.solve(M1, R.T @ (eta[:3] - r.eta[:3]))
    ed, nd = J(eta) @ nu, m.nu_dot(eta, nu, tau)
    z1_dot = (z1(eta + eps * ed, nu + eps * nd, t + eps) - z1(eta - eps * ed, nu - eps * nd, t - eps)) / (2 * eps)
    r = traj(t)
    R = J1(eta[3:])
    e = R.T @ (eta[:3] - r.eta[:3])
    vd = R.T @ r.eta_dot[:3]
    z = z1(eta, nu, t)
    Gamma = S(M1 @ vd) - M1 @ S(vd)
    f1 = bs._rhs(eta, nu)[:3] + S(nu[3:]) @ (M1 @ nu[:3])
    h = f1 - M1 @ (R.T @ r.eta_ddot[:3]) + k.k_e * z - k.k_e ** 2 * np.linalg.solve(M1, e)
    rhs = S(M1 @ z) @ nu[3:] + Gamma @ nu[3:] + np.array([tau[0], 0, 0]) + h
    assert np.allclose(M1 @ z1_dot, rhs, atol=1e-6)
    # The printed eq 3.11 (S(M1 z1) + Gamma without nu2) is a matrix, not a force; the terms the
    # missing nu2 multiplies are a large part of M1 z1_dot at this state, so they matter.
    nu2_terms = (S(M1 @ z) + Gamma) @ nu[3:]
    assert np.linalg.norm(nu2_terms) > 0.2 * np.linalg.norm(M1 @ z1_dot)
    # The controller's alpha (eq 3.16) is built on the corrected form: with its own output
    # applied (u1 = alpha_1), M1 z1_dot = S(M1 phi) nu2 + B[:, (q, r)] z2 - M1^-1 e - M1^-1 K_phi phi,
    # z2 = (q, r) - alpha_{2,3} (eq 3.18); the roll column of B multiplies the measured p.
    out = bs.step(t, eta, nu, r, 0.002)
    alpha, phi, B_nu, e_c = bs._alpha(eta, nu, r)
    assert out.tau[0] == pytest.approx(alpha[0]) and np.allclose(phi, z - k.delta)
    nd_c = m.nu_dot(eta, nu, out.tau)
    z1_dot_c = (z1(eta + eps * ed, nu + eps * nd_c, t + eps) - z1(eta - eps * ed, nu - eps * nd_c, t - eps)) / (2 * eps)
    z2 = nu[4:6] - alpha[1:]
    M1_inv = np.linalg.inv(M1)
    closed = S(M1 @ phi) @ nu[3:] + B_nu[:, 1:] @ z2 - M1_inv @ e_c - M1_inv @ (k.K_phi * phi)
    assert np.allclose(M1 @ z1_dot_c, closed, atol=1e-5 * (1 + np.abs(closed).max()))


def test_backstepping_tracks_in_ideal_conditions(mares_params):
    """Decoupled model as plant, fast loop (500 Hz), start on the spiral: V3 stays bounded and
    the position error settles near the ball set by delta (eq 3.23 has the e^T delta term)."""
    m = _decoupled(mares_params)
    traj = Helix((0, 0), 20.0, 2.0, 0.08, SpeedProfile(1.0, 60.0, 800.0))
    k = BacksteppingGains(5.0, np.array([500.0, 1000, 1000]), np.array([10.0, 10]), np.array([-0.2, 0, 0]))
    res, log = closed_loop(m, Backstepping(m, k), traj, 60.0, np.array([20.0, 0, 2, 0, 0, np.pi / 2]),
                           rate=500.0, dt=0.002)      # (ran at 200 Hz before the period check)
    assert res.diverged_at is None
    err = np.linalg.norm(res.position[-1] - traj(60.0).eta[:3])
    assert err < 2.0
    V = np.array([x[1] for x in log])
    assert V[-1] < V[0]


class _Boom:
    actuated = None

    def step(self, t, eta, nu, ref, dt):
        if t > 1.0:
            raise FloatingPointError("overflow")
        return ControlOutput(tau=np.full(6, np.nan) if t > 0.5 else np.ones(6))


def test_safe_controller_replaces_non_finite_output():
    sc = SafeController(_Boom())
    ref = fixed_ref(np.zeros(6))(0.0)
    assert np.all(sc.step(0.0, np.zeros(6), np.zeros(6), ref, 0.02).tau == 1.0)
    out = sc.step(0.7, np.zeros(6), np.zeros(6), ref, 0.02)
    assert np.all(out.tau == 0) and sc.n_faults == 1
    out = sc.step(2.0, np.zeros(6), np.zeros(6), ref, 0.02)
    assert np.all(out.tau == 0) and sc.n_faults == 2 and "overflow" in sc.last_fault
    out = sc.step(0.0, np.array([np.nan] + [0.0] * 5), np.zeros(6), ref, 0.02)
    assert np.all(out.tau == 0) and sc.n_faults == 3


class _Short:
    actuated = [0, 2, 4, 5]

    def step(self, t, eta, nu, ref, dt):
        return ControlOutput(tau=np.ones(4))        # a plugin's mistake: 4 entries, not 6


def test_safe_controller_refuses_an_output_of_the_wrong_shape():
    """The allocation reads six entries: a law's tau of another shape is a counted fault and
    zero force, never read past its end."""
    sc = SafeController(_Short())
    out = sc.step(0.0, np.zeros(6), np.zeros(6), fixed_ref(np.zeros(6))(0.0), 0.02)
    assert out.tau.shape == (6,) and np.all(out.tau == 0)
    assert sc.n_faults == 1 and sc.last_fault == "controller output of the wrong shape"
