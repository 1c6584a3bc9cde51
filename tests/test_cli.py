"""The main job end to end, as a user runs it: a real process, a summary, files written."""
from __future__ import annotations

import json
import subprocess
import sys

import yaml

from tests.conftest import ROOT


def test_auv_sim_runs_a_scenario(tmp_path):
    src = yaml.safe_load((ROOT / "configs" / "scenarios" / "constant_thrust.yaml").read_text())
    src["vehicle"] = str(ROOT / "configs" / "vehicles" / "mares.yaml")
    src["sensors"] = str(ROOT / "configs" / "sensors" / "default.yaml")
    src["duration"] = 10.0
    sc = tmp_path / "short.yaml"
    sc.write_text(yaml.safe_dump(src))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "batch.cli", str(sc), "--out", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "summary" in proc.stdout
    summ = json.loads((out / "summary.json").read_text())
    assert summ["sim_time_s"] == 10.0
    assert summ["finite"] is True
    assert summ["depth_samples"] == 100 or summ["depth_samples"] == 101
    assert (out / "run.png").stat().st_size > 10_000
    assert (out / "history.npz").exists()


def test_auv_sim_reports_config_errors(tmp_path):
    sc = tmp_path / "bad.yaml"
    sc.write_text("name: bad\nvehicle: nowhere.yaml\nduration: 1\n")
    proc = subprocess.run([sys.executable, "-m", "batch.cli", str(sc)], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 2
    assert "vehicle: file not found" in proc.stdout
    assert "Traceback" not in proc.stdout + proc.stderr
