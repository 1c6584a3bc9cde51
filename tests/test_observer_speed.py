"""The observers' fast per-tick forms (issue 15) against the plain matrix forms of the same
equations: the PCH observer's scalar sub-step against eqs 2.14-2.15 + 6.27 with C(nu), D(nu)
formed; the EKF's analytic Jacobian against a central finite difference; its compiled Kalman
update against the numpy Joseph form; the Lyapunov observer's closed-form transition against
expm. Plus a generous bound on the per-update cost (the figures are in
benchmarks/bench_observers.py)."""
from __future__ import annotations

import time

import numpy as np
import pytest

from autopilot.observers.ekf import EKF, EKFGains, ModelConstants, _selection, f_and_jacobian, selection_matrix
from autopilot.observers.fused import FusedObserver
from autopilot.observers.kernels import kf_update
from autopilot.observers.lyapunov import chain_matrices, chain_transition
from autopilot.observers.pch import PCHObserver, PCHObserverGains
from auv.vehicle.kinematics import J, J1, J2, wrap_angle
from auv.vehicle.messages import BeaconFix, DepthSample, InsSample


def _random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    eta = rng.normal(size=6) * [20, 20, 10, 0.4, 0.4, 3.0]
    nu = rng.normal(size=6) * [1.0, 0.3, 0.3, 0.2, 0.2, 0.2]
    return eta, nu


def _pch_rhs_matrix_form(obs: PCHObserver, eta, nu, tau, t, ins, dep):
    """eqs 2.14-2.15 plus the injection of eq 6.27 (erratum sign), with the matrices formed."""
    m, k = obs.model, obs.k
    R1, R2 = J1(eta[3:]), J2(eta[3:])
    C, D = m.C(nu), m.D(nu)
    eta_dot = np.r_[R1 @ nu[:3], R2 @ nu[3:]]
    force = tau - C @ nu - D @ nu - m.g(eta)
    inj_eta, inj_force = np.zeros(6), np.zeros(6)
    if dep is not None and t - dep.t_meas <= k.max_age:
        e_z = dep.depth - eta[2]
        inj_eta[2] = k.D_o1 * k.lambda_z * e_z
        inj_force[:3] = R1.T @ [0.0, 0.0, k.lambda_z * e_z]
    if ins is not None and t - ins.t_meas <= k.max_age:
        e_a = wrap_angle(ins.euler - eta[3:])
        inj_eta[3:] = np.array(k.D_o2) * np.array(k.Lambda2) * e_a
        inj_force[3:] += R2.T @ (np.array(k.Lambda2) * e_a)
        inj_force += (np.diag(k.D_o3) - (C + D)) @ (np.r_[ins.velocity, ins.omega] - nu)
    s = k.injection_sign
    return eta_dot + s * inj_eta, m.M_inv @ (force + s * inj_force)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_pch_scalar_substep_is_the_matrix_form(mares, sign):
    rng = np.random.default_rng(15)
    gains = PCHObserverGains(injection_sign=sign)
    worst = 0.0
    for trial in range(30):
        eta, nu = _random_state(rng)
        tau = rng.normal(size=6) * [5, 5, 5, 0.5, 0.5, 0.5]
        obs = PCHObserver(mares, gains, eta, nu, t0=1.0)
        ins = InsSample(1.0 - 0.3 * (trial % 3 == 1), 1.0, eta[3:] + rng.normal(size=3) * 0.05,
                        nu[3:] + rng.normal(size=3) * 0.05, nu[:3] + rng.normal(size=3) * 0.1, np.zeros(3))
        dep = DepthSample(0.4 if trial % 4 == 0 else 0.9, 1.0, eta[2] + rng.normal() * 0.3)   # 0.6 s old: unused
        obs.feed([ins, dep] if trial % 5 else [dep])
        h = 0.013
        obs._advance(1.0 + h, tau.tolist())
        eta_dot, nu_dot = _pch_rhs_matrix_form(obs, eta, nu, tau, 1.0, obs.ins, obs._depth)
        eta_ref = eta + h * eta_dot
        eta_ref[3:] = wrap_angle(eta_ref[3:])
        nu_ref = nu + h * nu_dot
        assert obs.t == pytest.approx(1.0 + h, abs=1e-15)
        scale = 1.0 + np.abs(np.r_[eta, nu]).max()
        worst = max(worst, np.abs(np.r_[obs.eta - eta_ref, obs.nu - nu_ref]).max() / scale)
    assert worst < 1e-13


def test_the_ekf_jacobian_is_the_central_difference(mares):
    c = ModelConstants(mares)
    rng = np.random.default_rng(4)
    for _ in range(20):
        eta, nu = _random_state(rng)
        x = np.r_[eta, nu]
        tau = rng.normal(size=6) * [5, 5, 5, 0.5, 0.5, 0.5]
        f, A = f_and_jacobian(x.tolist(), tau.tolist(), c)
        # the vector field itself: eqs 2.14-2.15 as the model computes them
        assert np.allclose(f, np.r_[J(eta) @ nu, mares.nu_dot(eta, nu, tau)], rtol=1e-12, atol=1e-12)
        h = 1e-6
        A_fd = np.empty((12, 12))
        for i in range(12):
            xp, xm = x.copy(), x.copy()
            xp[i] += h
            xm[i] -= h
            A_fd[:, i] = (f_and_jacobian(xp.tolist(), tau.tolist(), c)[0]
                          - f_and_jacobian(xm.tolist(), tau.tolist(), c)[0]) / (2 * h)
        assert np.abs(A - A_fd).max() <= 1e-6 * np.abs(A).max()
        assert np.allclose(A, A_fd, rtol=1e-6, atol=1e-6 * np.abs(A).max())


@pytest.mark.parametrize("m", [1, 2, 9])
def test_the_compiled_kalman_update_is_the_joseph_form(m):
    rng = np.random.default_rng(m)
    n = 18
    L = rng.normal(size=(n, n))
    P = L @ L.T / n + np.eye(n) * 0.01
    H_cols = _selection([tuple(rng.choice(n, size=1 + i % 2, replace=False)) for i in range(m)])
    H = selection_matrix(H_cols)
    assert H.sum() == sum(1 + i % 2 for i in range(m))
    R = rng.uniform(0.01, 0.1, size=m)
    x = rng.normal(size=n)
    innov = rng.normal(size=m) * 0.1
    S = H @ P @ H.T + np.diag(R)
    K = P @ H.T @ np.linalg.inv(S)
    I_KH = np.eye(n) - K @ H
    P_ref = I_KH @ P @ I_KH.T + K @ np.diag(R) @ K.T
    x_ref = x + K @ innov
    x_ref[3:6] = wrap_angle(x_ref[3:6])
    nis_ref = innov @ np.linalg.solve(S, innov)
    work = (np.zeros((n, m)), np.zeros((m, m)), np.zeros((m, m + n + 1)), np.zeros((n, m)))
    x1, P1 = x.copy(), P.copy()
    nis = kf_update(x1, P1, H_cols, R, innov, 0.0, 3, 6, *work)
    assert nis == pytest.approx(nis_ref, rel=1e-10)
    assert np.allclose(x1, x_ref, rtol=1e-10, atol=1e-12)
    assert np.allclose(P1, P_ref, rtol=1e-9, atol=1e-12) and np.array_equal(P1, P1.T)
    # the gate: an innovation beyond it leaves x and P as they were
    x2, P2 = x.copy(), P.copy()
    assert kf_update(x2, P2, H_cols, R, innov, 0.5 * nis_ref, 3, 6, *work) == pytest.approx(-nis_ref, rel=1e-10)
    assert np.array_equal(x2, x) and np.array_equal(P2, P)


def test_the_ekf_kernels_compiled_are_their_interpreted_code_bit_for_bit(mares):
    """The EKF's prediction (vector field, Jacobian, covariance: kernels.ekf_predict with
    ekf_field and ekf_nu_terms) and its INS update (kernels.ekf_ins_update with kf_update),
    compiled and run by the interpreter (auv.jit.interpreted), on 40 random states and
    covariances: x and P equal bit for bit; and a late fix and a depth update through the
    observer leave P symmetric."""
    from autopilot.observers import kernels
    from auv.jit import interpreted
    from autopilot.kernel_terms import J1_rows
    predict_py = interpreted(kernels.ekf_predict, ekf_field=kernels.ekf_field,
                             ekf_nu_terms=kernels.ekf_nu_terms, J1_rows=J1_rows)
    ins_py = interpreted(kernels.ekf_ins_update, kf_update=kernels.kf_update)
    obs = EKF(mares, EKFGains(), np.zeros(6))
    mc = obs._mc
    rng = np.random.default_rng(21)
    for _ in range(40):
        eta, nu = _random_state(rng)
        x = np.r_[eta, nu, rng.normal(size=6) * 0.003]
        L = rng.normal(size=(18, 18))
        P = L @ L.T / 18 + np.eye(18) * 1e-3
        tau = rng.normal(size=6) * [5, 5, 5, 0.5, 0.5, 0.5]
        dt = rng.uniform(0.001, 0.05)
        out = []
        for fn in (kernels.ekf_predict, predict_py):
            xx, PP = x.copy(), P.copy()
            work = tuple(np.zeros_like(w) if w.dtype == float else w for w in obs._work_predict)
            fn(xx, PP, tau, dt, obs._bias_rate, obs._Qc_diag, mc.WB, obs._rW, mc.M, mc.M_inv, mc.D, *work)
            out.append((xx, PP))
        assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])
        z = [eta[3:] + rng.normal(size=3) * 0.01, nu[3:] + rng.normal(size=3) * 0.01,
             nu[:3] + rng.normal(size=3) * 0.05]
        res = []
        for fn in (kernels.ekf_ins_update, ins_py):
            xx, PP = x.copy(), P.copy()
            work = tuple(np.zeros_like(w) for w in obs._work_update[9])
            nis = fn(xx, PP, *z, obs._H_ins, obs._R_ins, np.zeros(9), *work)
            res.append((nis, xx, PP))
        assert res[0][0] == res[1][0] > 0.0
        assert np.array_equal(res[0][1], res[1][1]) and np.array_equal(res[0][2], res[1][2])
        assert np.array_equal(res[0][2], res[0][2].T)
    obs.update(1.0, [DepthSample(0.99, 1.0, 0.3), BeaconFix(0.7, 1.0, np.array([0.5, 0.2, 0.0]), 0.5)],
               np.zeros(6))
    assert obs.accepted_fixes == 1 and obs.nis_count["depth"] == 1
    assert np.array_equal(obs.P, obs.P.T) and np.all(np.linalg.eigvalsh(obs.P) > 0)


@pytest.mark.parametrize("gyro", [True, False])
def test_the_lyapunov_scalar_substep_is_the_model(mares, gyro):
    """One forward-Euler sub-step of the Lyapunov observer's prediction against the model's
    own eq 2.15 (``VehicleModel.nu_dot`` with the bias force J^T b) and J(eta) nu, plus the
    attitude and rate injections of a fresh INS sample (none for one 0.6 s old)."""
    from autopilot.observers.lyapunov import LyapunovGains, LyapunovObserver
    rng = np.random.default_rng(16)
    gains = LyapunovGains()
    worst = 0.0
    for trial in range(30):
        eta, nu = _random_state(rng)
        tau = rng.normal(size=6) * [5, 5, 5, 0.5, 0.5, 0.5]
        b = rng.normal(size=6) * [2, 2, 1, 0, 0, 0] if trial % 3 else rng.normal(size=6) * [2, 2, 1, 0.1, 0.1, 0.1]
        obs = LyapunovObserver(mares, gains, eta, nu, t0=1.0, use_gyro=gyro)
        obs.b = b.copy()
        fresh = trial % 4 != 0
        ins = InsSample(1.0 if fresh else 0.4, 1.0, eta[3:] + rng.normal(size=3) * 0.05,
                        nu[3:] + rng.normal(size=3) * 0.05, nu[:3], np.zeros(3))
        obs._feed([ins])
        h = 0.013
        obs._advance(1.0 + h, tau)
        eta_dot = J(eta) @ nu
        nu_dot = mares.nu_dot(eta, nu, tau, b)
        if fresh:
            eta_dot[3:] += gains.att_rate * wrap_angle(ins.euler - eta[3:])
            if gyro:
                nu_dot[3:] += gains.rate_rate * (ins.omega - nu[3:])
        eta_ref = eta + h * eta_dot
        eta_ref[3:] = wrap_angle(eta_ref[3:])
        scale = 1.0 + np.abs(np.r_[eta, nu, b]).max()
        err = np.r_[obs.eta - eta_ref, obs.nu - (nu + h * nu_dot), obs.b - (b - h * b / gains.bias_T)]
        worst = max(worst, np.abs(err).max() / scale)
    assert obs.t == pytest.approx(1.0 + h, abs=1e-15)
    assert worst < 1e-13


def test_the_lyapunov_transition_is_expm():
    for m, T, s in [(32.0, 100.0, 0.3), (75.0, 100.0, 2.5), (41.0, 10.0, 7.0)]:
        assert np.allclose(chain_transition(m, T, s), chain_matrices(m, T, s)[0], rtol=1e-12, atol=1e-14)


def test_an_update_is_cheap(mares):
    """A generous bound (the target is 25 us on this machine; the figures are in
    benchmarks/bench_observers.py): the fused observer and the EKF under 1 ms of CPU per update."""
    eta0 = np.array([0.0, 0, 5, 0, 0, 0])
    makers = {"fused": lambda: FusedObserver(PCHObserver(mares, PCHObserverGains(), eta0)),
              "ekf": lambda: EKF(mares, EKFGains(), eta0)}
    tau = np.array([4.0, 0, 0, 0, 0, 0.1])
    for name, mk in makers.items():
        obs, best = mk(), float("inf")
        t = 0.0
        for k in range(300):
            t += 0.02
            s = [InsSample(t, t, np.array([0.0, 0.0, 0.02 * t]), np.zeros(3), np.array([1.0, 0, 0]),
                           np.array([t, 0.0, 5.0])), DepthSample(t, t, 5.0)]
            if k % 50 == 0:
                s.append(BeaconFix(t - 0.3, t, np.array([t, 0.0, 5.0]), 0.3))
            c0 = time.process_time()
            obs.update(t, s, tau)
            if k > 50:                                 # compiled / warm
                best = min(best, time.process_time() - c0)
        assert best < 1e-3, (name, best)


_REPLAY = """
import sys
import numpy as np
from autopilot.observers.fused import FusedObserver
from autopilot.observers.lyapunov import LyapunovGains, LyapunovObserver
from autopilot.observers.pch import PCHObserver, PCHObserverGains
from auv.vehicle.messages import BeaconFix, DepthSample, InsSample
from auv.vehicle.model import VehicleModel, load_vehicle


def replay(mares):
    rng = np.random.default_rng(7)
    eta0, nu0 = np.array([0.0, 0, 5, 0.05, 0.02, 0.3]), np.array([1.0, 0.05, 0, 0, 0, 0.01])
    makers = [lambda: FusedObserver(PCHObserver(mares, PCHObserverGains(h_max=0.007), eta0, nu0)),
              lambda: PCHObserver(mares, PCHObserverGains(injection_sign=-1.0), eta0, nu0),
              lambda: LyapunovObserver(mares, LyapunovGains(h_max=0.008), eta0, nu0),
              lambda: LyapunovObserver(mares, LyapunovGains(), eta0, nu0, use_gyro=False)]
    obs = [mk() for mk in makers]
    rows = []
    t = 0.0
    for k in range(400):
        t += 0.02
        s = []
        if k % 7 != 3:                       # INS dropouts: the injections switch off and on
            s.append(InsSample(t - 0.004, t, np.array([0.02 * np.sin(t), 0.01, 0.3 + 0.02 * t])
                               + rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.01,
                               np.array([1.0, 0.05, 0]) + rng.normal(size=3) * 0.02,
                               np.array([t, 0.2 * t, 5.0]) + rng.normal(size=3)))
        if k % 5 == 0:
            s.append(DepthSample(t - 0.01, t, 5.0 + rng.normal() * 0.05))
        if k % 50 == 7:
            s.append(BeaconFix(t - 0.3, t, np.array([t, 0.2 * t, 5.0]) + rng.normal(size=3), 0.5))
        tau = np.array([4.0, 0.5 * np.sin(t), 1.0, 0, 0.2, 0.1 * np.cos(0.3 * t)])
        for o in obs:
            e = o.update(t, s, tau)
            rows.append(np.r_[e.t, e.eta, e.nu])
    return np.array(rows)


if __name__ == "__main__":
    np.save(sys.argv[2], replay(VehicleModel(load_vehicle(sys.argv[1]))))
"""


def test_the_compiled_predictions_are_the_interpreted_ones_bit_for_bit(mares, tmp_path):
    """The PCH and Lyapunov observers' sub-steps (autopilot/observers/predict.py) compiled, and
    run by the interpreter (AUV_JIT=python, as on a cold numba cache while the compile runs in
    the background), give the same estimates bit for bit over 400 updates with INS dropouts,
    depth and fixes: a run is the same whenever the compiled kernel comes in."""
    import os
    import subprocess
    import sys

    from tests.conftest import MARES, ROOT
    script = tmp_path / "replay.py"
    script.write_text(_REPLAY)
    subprocess.run([sys.executable, str(script), str(MARES), str(tmp_path / "py.npy")], check=True,
                   timeout=300, cwd=str(ROOT), env={**os.environ, "AUV_JIT": "python",
                                                    "PYTHONPATH": str(ROOT)})
    from autopilot.observers.predict import lyapunov_advance, pch_advance
    ns: dict = {}
    exec(compile(_REPLAY, "replay", "exec"), ns)
    ns["replay"](mares)
    for kernel in (pch_advance, lyapunov_advance):
        kernel.wait()                        # compiled from here on (in this process)
        assert kernel.fast is kernel.disp
    compiled = ns["replay"](mares)
    interpreted = np.load(tmp_path / "py.npy")
    assert compiled.shape == (1600, 13) and np.isfinite(compiled[::4]).all()   # the fused run
    assert np.array_equal(compiled, interpreted, equal_nan=True)
