"""The per-tick numerical core after the speed rewrite of issue 15 (controllers, guidance, LOS,
allocation on Python floats; backstepping in one compiled kernel): the same outputs as before,
replayed from a recording of the code before the rewrite (tests/control_replay.py), and the
contracts the autopilot relies on (outputs are fresh each tick, the finite-output guard).
Timing figures are in benchmarks/bench_controllers.py; here only a generous bound."""
from __future__ import annotations

import time

import numpy as np
import pytest

from autopilot.control.base import ControlOutput, SafeController
from autopilot.guidance.trajectories import Reference
from tests import control_replay
from tests.conftest import ROOT
from tests.references import recording, stand_in_warning

RECORDED = ROOT / "tests" / "data" / "control_replay.npz"

# Where the old code summed products through BLAS (fused multiply-adds) the float code sums
# left to right: the controllers' outputs may differ in the last bits (measured: at most
# 1.5e-14 of max(|value|, 1); the guidance, LOS, trajectories and allocation are identical).
CONTROLLER_REL = 1e-12
STAND_IN_REL = 1e-9


@pytest.fixture(scope="module")
def replay():
    """(recording, replay, own): the recording made on this kind of machine (own), or on a
    machine kind without one the first recording (tests/references.py)."""
    path, own = recording(RECORDED)
    rec = dict(np.load(path))
    return rec, control_replay.run(rec), own


def _controller_key(k: str) -> bool:
    return k.split("/")[0] in control_replay.controllers(control_replay._model())


def test_the_recording_covers_every_law_form_and_guidance_stage(replay):
    rec, new, _ = replay
    assert set(rec) == set(new)
    names = {k.split("/")[0] for k in rec}
    assert {"pch_literal", "pch_tracking", "pch_l2", "pch_adaptive", "pch_adaptive_thesis", "upch",
            "upch_3dof", "bounded", "bounded_3dof", "backstepping", "los_paced", "los_plain", "trajectory",
            "mission", "hold", "los", "alloc"} <= names
    seq = rec["mission/seq"]
    assert seq[-1, 3] == 1 and len(np.unique(seq[:, 0])) == 6          # every leg, then station keeping
    assert rec["los/n_guarded"][0] > 0                                 # the LOS guard was exercised
    gov = rec["bounded/extra"]                                         # (r_ok, u_ok): both caps bind
    assert gov[:, 0].min() < 0.5 and gov[:, 1].min() < 2.0


def test_guidance_los_trajectories_and_allocation_are_bit_identical(replay):
    rec, new, own = replay
    diff = [k for k in rec if not _controller_key(k) and not np.array_equal(rec[k], new[k])]
    if diff and not own:
        stand_in_warning(RECORDED, "python tests/record_references.py")
        for k in diff:
            np.testing.assert_allclose(new[k], rec[k], rtol=STAND_IN_REL, atol=STAND_IN_REL, err_msg=k)
    else:
        assert diff == []


def test_controllers_match_the_recording_to_the_last_bits(replay):
    rec, new, own = replay
    rel = CONTROLLER_REL if own else STAND_IN_REL
    worst = {}
    for k in rec:
        if _controller_key(k):
            a, b = rec[k], new[k]
            assert a.shape == b.shape, k
            worst[k] = float(np.max(np.abs(a - b) / np.maximum(np.abs(a), 1.0), initial=0.0))
    assert max(worst.values()) <= rel, {k: v for k, v in worst.items() if v > rel}
    # the same to the bit where no sum of products is involved: the desired pose passed through
    assert all(np.array_equal(rec[k], new[k]) for k in rec if _controller_key(k) and k.endswith("/eta_d"))


def test_outputs_are_fresh_each_tick_and_not_mutated_later():
    """The autopilot keeps out.tau, out.eta_d and out.extra in its log row: a later step must
    not write into them (no reused output buffers)."""
    m = control_replay._model()
    inputs = control_replay.controller_inputs(5)
    for name, c in control_replay.controllers(m).items():
        kept = []
        for (t, eta, nu, e_d, v_d, a_d, j_d) in inputs:
            out = c.step(t, eta, nu, Reference(e_d, v_d, a_d, j_d), 0.02)
            c.applied(np.clip(out.tau, -80, 80))
            kept.append((out, out.tau.copy(), {k: np.copy(v) for k, v in out.extra.items()}))
        for out, tau, extra in kept:
            assert np.array_equal(out.tau, tau), name
            assert all(np.array_equal(out.extra[k], v) for k, v in extra.items()), name
        assert len({id(o.tau) for o, _, _ in kept}) == len(kept)


def test_read_only_or_float32_inputs_give_the_same_outputs_and_no_new_compile():
    """A plugin observer's or guidance's arrays may be read-only (a sample's arrays are) or
    float32: numba would compile a new signature for them in the middle of a run (about a
    second, measured for the bounded law, in the calling thread). Every law steps on them as on
    its own float64 arrays: the same outputs, no signature added to any kernel."""
    from auv.jit import BackgroundKernel
    from autopilot.control import _kernels, pch_kernel, underactuated_kernel
    m = control_replay._model()
    inputs = control_replay.controller_inputs(3)

    def frozen(a, k):
        b = np.array(a, dtype=np.float32).astype(np.float64) if k == 1 else np.array(a, dtype=float)
        if k == 0:
            b.flags.writeable = False
        return b

    kernels = [k.disp if isinstance(k, BackgroundKernel) else k for k in
               (pch_kernel.pch_step, underactuated_kernel.bounded_step, underactuated_kernel.thesis_step,
                _kernels.backstepping_step)]
    for name in control_replay.controllers(m):
        plain, odd = control_replay.controllers(m)[name], control_replay.controllers(m)[name]
        for (t, eta, nu, e_d, v_d, a_d, j_d) in inputs:        # warm: the signatures they use
            out = plain.step(t, eta, nu, Reference(e_d, v_d, a_d, j_d), 0.02)
            plain.applied(np.clip(out.tau, -80, 80))
        plain = control_replay.controllers(m)[name]
        before = [len(k.signatures) for k in kernels]
        for k in (0, 1):
            for (t, eta, nu, e_d, v_d, a_d, j_d) in inputs:
                args = [frozen(a, k) for a in (eta, nu, e_d, v_d, a_d, j_d)]
                want = plain.step(t, *[frozen(a, 2) for a in args[:2]],
                                  Reference(*[frozen(a, 2) for a in args[2:]]), 0.02)
                got = odd.step(t, args[0], args[1], Reference(*args[2:]), 0.02)
                assert got.tau.tobytes() == want.tau.tobytes(), name
                plain.applied(np.clip(want.tau, -80, 80))
                odd.applied(np.clip(got.tau, -80, 80))
        assert [len(k.signatures) for k in kernels] == before, (name, before)


def test_guidance_references_are_fresh_each_tick():
    from autopilot.guidance.guidance import HeadingFilter, LOSGuidance, Pacing
    from autopilot.guidance.los import LineOfSight
    from autopilot.guidance.trajectories import Helix, SpeedProfile
    g = LOSGuidance(Helix((0, 0), 20.0, 2.0, 0.0, SpeedProfile(1.0, 10.0, 100.0)), LineOfSight(),
                    Pacing(), HeadingFilter(1.0))
    kept = []
    for k in range(5):
        ref, des = g(1.0 + 0.02 * k, np.array([20.0, 1.0 * k, 2.0, 0.0, 0.0, 1.6]))
        kept.append((ref, ref.eta.copy(), des, des.eta.copy()))
    for ref, r, des, d in kept:
        assert np.array_equal(ref.eta, r) and np.array_equal(des.eta, d)


@pytest.mark.parametrize("bad", ["nan_nu", "huge_nu", "nan_ref", "short_nu", "column_ref", "list_eta"])
def test_the_guard_still_catches_what_the_float_code_meets(bad):
    """Non-finite inputs, finite ones that overflow inside the law, and a state or reference
    of another shape than (6,) (the compiled kernels read 6 entries) give the safe output
    (zero force) and a counted fault, never an exception."""
    m = control_replay._model()
    (t, eta, nu, e_d, v_d, a_d, j_d), = control_replay.controller_inputs(1)
    if bad == "nan_nu":
        nu = nu.copy()
        nu[2] = np.nan
    elif bad == "huge_nu":
        nu = np.full(6, 1e307)                 # finite, but D_a nu overflows
    elif bad == "nan_ref":
        e_d = e_d.copy()
        e_d[0] = np.inf
    elif bad == "short_nu":
        nu = nu[:5].copy()
    elif bad == "column_ref":
        e_d = e_d.reshape(6, 1).copy()
    else:
        eta = eta.tolist()
    for name, c in control_replay.controllers(m).items():
        s = SafeController(c)
        out = s.step(t, eta, nu, Reference(e_d, v_d, a_d, j_d), 0.02)
        assert s.n_faults == 1 and np.array_equal(out.tau, np.zeros(6)), name
        assert "fault" in out.extra


def test_output_and_reference_keep_their_fields():
    a, b = ControlOutput(np.zeros(6)), ControlOutput(np.ones(6), 2.0, np.ones(6), {"x": 1})
    assert np.isnan(a.H_s) and a.eta_d is None and a.extra == {} and a.extra is not ControlOutput(np.zeros(6)).extra
    assert b.H_s == 2.0 and b.extra["x"] == 1
    z = np.zeros(6)
    r = Reference(np.ones(6), z, z, z)
    assert r.eta[0] == 1.0 and r.eta_dddot is z and "Reference(" in repr(r)


def test_a_controller_step_is_well_under_a_control_period():
    """Generous bound (the figures are in benchmarks/bench_controllers.py): the slowest law
    inside its guard takes well under 1 ms of CPU per step (50 Hz ticks leave 20 ms)."""
    m = control_replay._model()
    inputs = control_replay.controller_inputs(64)
    worst = 0.0
    for name, c in control_replay.controllers(m).items():
        s = SafeController(c)
        refs = [(t, eta, nu, Reference(e_d, v_d, a_d, j_d)) for (t, eta, nu, e_d, v_d, a_d, j_d) in inputs]
        for (t, eta, nu, r) in refs[:5]:
            s.step(t, eta, nu, r, 0.02)                      # warm-up (the compiled kernel)
        best = float("inf")
        for _ in range(3):
            t0 = time.process_time()
            for (t, eta, nu, r) in refs:
                s.step(t, eta, nu, r, 0.02)
            best = min(best, (time.process_time() - t0) / len(refs))
        worst = max(worst, best)
    assert worst < 1e-3


def test_the_compiled_laws_are_their_interpreted_kernels_bit_for_bit(tmp_path):
    """Every controller form run with its compiled kernels (the chapter 4 PCH laws' step, the
    underactuated law's in both forms, backstepping's) and with the same kernels run by the interpreter (AUV_JIT=python, as on a
    cold numba cache while the compile runs in the background): the same outputs bit for bit,
    over 2000 steps (CPython's x ** 2 and the compiled square differ for about 1 value in 1500:
    the kernels square by products)."""
    N = 2000
    import os
    import subprocess
    import sys

    from autopilot.control import pch_kernel, underactuated_kernel
    script = tmp_path / "laws.py"
    script.write_text("import sys, numpy as np\nfrom tests import control_replay as r\n"
                      f"m = r._model()\nnp.savez(sys.argv[1], **r.run_controllers(m, r.controller_inputs({N})))\n")
    subprocess.run([sys.executable, str(script), str(tmp_path / "py.npz")], check=True, timeout=300,
                   cwd=str(ROOT), env={**os.environ, "AUV_JIT": "python", "PYTHONPATH": str(ROOT)})
    m = control_replay._model()
    inputs = control_replay.controller_inputs(N)
    control_replay.run_controllers(m, inputs[:2])
    for kernel in (underactuated_kernel.bounded_step, underactuated_kernel.thesis_step, pch_kernel.pch_step):
        kernel.wait()                                   # compiled from here on (in this process)
        assert kernel.fast is kernel.disp
    compiled = control_replay.run_controllers(m, inputs)
    interpreted = dict(np.load(tmp_path / "py.npz"))
    assert set(compiled) == set(interpreted) and len(compiled["bounded/tau"]) == N
    assert [k for k in compiled if not np.array_equal(compiled[k], interpreted[k], equal_nan=True)] == []
