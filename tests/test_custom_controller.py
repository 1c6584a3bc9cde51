"""Bring your own controller: examples/custom_controller/ is a separate package (its own
pyproject.toml) whose law registers in the ``auv.controllers`` entry point group. Installed
into a temporary folder (never into this environment) and put on PYTHONPATH, it is seen by
the registry of every process: `auv sim` flies it in-process, `auv run` flies it in the
autopilot process against the plant process, with the ground station over MAVLink on
loopback. Its gain keys are checked like a shipped law's, and without the package the
scenario fails with one line naming the known controllers.

Measured (2-core machine, load ~4): install 8 s with the environment's build backend, about
30 s when pip must build in isolation; `auv sim` 60 s simulated: tracking RMS 0.26 m (max
0.49 m), 10 of 3000 ticks beyond the thrusters; `auv run` of mission.yaml: 235 s simulated in
about 45 s of wall time, tracking RMS 2.1 m, on the return leg at 6 m depth within 0.21 m and
heading within 0.14 rad of the LOS heading."""
from __future__ import annotations

import ast
import contextlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import psutil
import pytest

from tests.conftest import ROOT

EXAMPLE = ROOT / "examples" / "custom_controller"
SCENARIO = EXAMPLE / "scenario.yaml"
MISSION = EXAMPLE / "mission.yaml"
NAME = "pd_feedforward"                     # the entry point's name: the scenario's `type:`


def run(cmd: list[str], timeout: float, site: Path | None = None) -> subprocess.CompletedProcess:
    """``cmd`` from the repository root, bounded by ``timeout`` s; with ``site`` on PYTHONPATH
    (before the current one). On a timeout the process and every child it started are killed
    by PID."""
    env = dict(os.environ)
    if site is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [env.get("PYTHONPATH")])])
    p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, start_new_session=True)
    try:
        out, _ = p.communicate(timeout=timeout)
    except BaseException:                       # a timeout (or Ctrl-C): stop them all by PID
        procs = []
        with contextlib.suppress(psutil.NoSuchProcess):
            parent = psutil.Process(p.pid)
            procs = [*parent.children(recursive=True), parent]
        for proc in procs:
            with contextlib.suppress(psutil.NoSuchProcess):
                proc.kill()
        p.communicate()
        raise
    return subprocess.CompletedProcess(cmd, p.returncode, out, "")


def auv(*args: str) -> list[str]:
    return [sys.executable, "-m", "auv.cli", *args]


def builds_without_isolation() -> bool:
    """setuptools builds a wheel without the `wheel` package from 70.1 on; before, pip needs
    `wheel` in the environment for --no-build-isolation (else it builds in an isolated one)."""
    import setuptools
    major, minor = (int(x) for x in setuptools.__version__.split(".")[:2])
    return (major, minor) >= (70, 1) or importlib.util.find_spec("wheel") is not None


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The example installed into a temporary folder (a copy of it is built, so nothing is
    written into the checkout)."""
    tmp = tmp_path_factory.mktemp("custom_controller")
    src = tmp / "src"
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    target = tmp / "site"
    isolation = ["--no-build-isolation"] if builds_without_isolation() else []
    r = run([sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
             "--no-deps", *isolation, "--target", str(target), str(src)], timeout=300)
    assert r.returncode == 0, r.stdout[-3000:]
    assert (target / "auv_pd_feedforward" / "law.py").is_file()
    return target


def test_the_installed_package_registers_in_the_controller_group(site):
    code = ("from importlib.metadata import entry_points; from auv import plugins; "
            "print(sorted(e.name for e in entry_points(group='auv.controllers'))); "
            f"print(plugins.lookup('controller', {NAME!r}).__name__)")
    r = run([sys.executable, "-c", code], timeout=60, site=site)
    assert r.returncode == 0, r.stdout
    names, cls = r.stdout.strip().splitlines()[-2:]
    assert {NAME, "underactuated_pch"} <= set(ast.literal_eval(names))   # beside the shipped laws
    assert cls == "PDFeedForwardPlugin"


def test_auv_sim_flies_the_plugin_law_in_process(site, tmp_path):
    """60 s on the 20 m circle at 4 m from 5 m off it, on the fused observer (output feedback):
    measured RMS 0.26 m and max 0.49 m after 30 s, 10 ticks beyond the thrusters."""
    out = tmp_path / "sim"
    r = run(auv("sim", str(SCENARIO), "--out", str(out), "--no-plots"), timeout=300, site=site)
    assert r.returncode == 0, r.stdout[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["stable"] and m["controller_faults"] == 0 and m["sim_time_s"] == pytest.approx(60.0)
    assert m["rms_pos_error_m"] < 1.0 and m["max_pos_error_m"] < 2.0
    assert abs(m["final_depth_m"] - 4.0) < 0.5                      # holds the circle's depth
    assert m["max_abs_roll_rad_after_settle"] < 0.2
    # the law's own counters (its counters()), reported as controller.<name>
    assert isinstance(m["controller.saturated"], int) and isinstance(m["controller.clipped"], int)
    assert m["controller.clipped"] > 0                               # the approach clips its command
    assert m["controller.saturated"] < 0.05 * 60 * 50                # < 5 % of the ticks


@pytest.fixture(scope="module")
def mission_run(site, tmp_path_factory):
    """`auv run examples/custom_controller/mission.yaml`: plant, autopilot and ground station
    as processes, zenoh and MAVLink on loopback, lockstep (paced at 60x, above what the
    processes reach here: the flag reaches the plant and costs nothing); (out, result)."""
    out = tmp_path_factory.mktemp("custom_mission") / "run"
    r = run(auv("run", str(MISSION), "--out", str(out), "--linger", "10", "--timeout", "240",
                "--speedup", "60"), timeout=300, site=site)
    return out, r


def test_auv_run_flies_the_mission_with_the_plugin_law(mission_run):
    out, r = mission_run
    assert r.returncode == 0, r.stdout[-3000:]
    assert f"({NAME}, fused observer)" in " ".join(r.stdout.split())    # the law that flew
    summ = json.loads((out / "ground" / "summary.json").read_text())
    assert summ["result"] == "complete" and summ["items_reached"] == [1, 2, 3]
    # lockstep holds the vehicle to real time until its mission starts: the station's
    # connect, upload, arm and start take their wall time (measured 3.0 s) on the vehicle's
    # clock too, not that times the lockstep speed (31-66 s were seen, from one run to the next)
    ast = json.loads((out / "autopilot_stats.json").read_text())
    assert ast["prelaunch_realtime"] and ast["first_drive_t"] < 15.0
    assert abs(summ["mission_start_vehicle_s"] - ast["first_drive_t"]) < 1.0
    m = json.loads((out / "metrics.json").read_text())
    assert m["hil"]["plant"]["speedup"] == 60.0
    # in lockstep the MAVLink side is polled every 5 ms of wall time, not after every tick
    assert 0 < ast["mavlink_polls"] < 0.5 * ast["loop"]["ticks"], (ast["mavlink_polls"], ast["loop"])
    assert m["stable"] and m["controller_faults"] == 0
    assert m["rms_pos_error_m"] < 4.0                               # measured 2.1 m
    assert m["saturated_fraction"] < 0.1                            # measured 0.2 %
    assert m["max_abs_roll_rad_after_settle"] < 0.5
    assert m["min_depth_m"] > -0.5 and m["final_depth_m"] < 0.5     # never out; surfaced at the end
    assert 5.0 < summ["max_depth"] < 7.0                            # the 6 m leg
    counters = m["hil"]["autopilot"]["counters"]                    # from the autopilot process
    assert {"controller.saturated", "controller.clipped"} <= set(counters)
    assert m["controller.saturated"] == counters["controller.saturated"]
    left = [p.pid for p in psutil.process_iter(["cmdline"])
            if str(out) in " ".join(p.info["cmdline"] or [])]
    assert not left                                                 # every child stopped


def test_auv_run_holds_depth_and_heading_on_the_return_leg(mission_run):
    """On the return to launch at 6 m (the middle of the 36 m leg, 5-25 m from home), truth
    against the reference: measured within 0.21 m of depth and 0.14 rad of the LOS heading,
    0.67 m off the leg."""
    out, r = mission_run
    assert r.returncode == 0, r.stdout[-3000:]
    log, h = np.load(out / "control_log.npz"), np.load(out / "history.npz")
    t = log["t"]
    i = np.clip(np.searchsorted(h["t"], t - 1e-9), 0, len(h["t"]) - 1)
    pos, euler, ref, eta_d = h["position"][i], h["euler"][i], log["ref_eta"], log["eta_d"]
    from_home = np.hypot(ref[:, 0], ref[:, 1])
    leg = (np.abs(ref[:, 2] - 6.0) < 0.05) & (from_home > 5.0) & (from_home < 25.0)
    assert leg.sum() > 400                                          # > 8 s of the leg at 50 Hz
    psi_err = (euler[leg, 2] - eta_d[leg, 5] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(pos[leg, 2] - 6.0).max() < 1.0
    assert np.abs(psi_err).max() < 0.5
    cross = np.abs(pos[leg, 0] * 20.0 - pos[leg, 1] * 30.0) / np.hypot(20.0, 30.0)   # off (0,0)-(30,20)
    assert cross.max() < 2.5


def test_an_unknown_gain_key_is_refused_with_the_closest_key(site, tmp_path):
    r = run(auv("sim", str(SCENARIO), "--out", str(tmp_path / "x"), "--set",
                '{"controller": {"lam_psos": 0.3}}'), timeout=120, site=site)
    assert r.returncode == 2
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1, r.stdout                                 # one line
    assert f"controller.lam_psos: unknown key for {NAME} (did you mean 'lam_pos'?)" in lines[0]


def test_without_the_package_the_scenario_names_the_known_controllers(tmp_path):
    if any(e.name == NAME for e in entry_points(group="auv.controllers")):
        pytest.skip(f"{NAME} is installed in this environment")
    r = run(auv("sim", str(SCENARIO), "--out", str(tmp_path / "x")), timeout=120)
    assert r.returncode == 2
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1, r.stdout
    assert "controller.type" in lines[0] and repr(NAME) in lines[0]
    for shipped in ("backstepping", "pch", "underactuated_pch"):
        assert shipped in lines[0]
    assert not (tmp_path / "x").exists()                            # nothing ran
