"""Config errors are one line naming the file and the key; nothing half-applied."""
from __future__ import annotations

import copy

import pytest
import yaml

from batch.scenario import load_scenario
from sensors import build_sensors
from tests.conftest import MARES, ROOT
from vehicle.config import ConfigError, Section, load_yaml
from vehicle.model import load_vehicle, vehicle_from_dict

BASE = load_yaml(MARES)


def _err(mutate) -> str:
    data = copy.deepcopy(BASE)
    mutate(data)
    with pytest.raises(ConfigError) as exc:
        vehicle_from_dict(data, "v.yaml")
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_missing_key_is_named():
    msg = _err(lambda d: d["drag"].pop("N_rr"))
    assert msg == "v.yaml: drag.N_rr: missing key"
    assert "rigid_body.mass: missing key" in _err(lambda d: d["rigid_body"].pop("mass"))


def test_wrong_type_is_named_with_unit():
    msg = _err(lambda d: d["rigid_body"].__setitem__("mass", "32 kg"))
    assert msg.startswith("v.yaml: rigid_body.mass: expected a number (kg)")
    msg = _err(lambda d: d["restoring"].__setitem__("r_b", [0, 0]))
    assert "restoring.r_b: expected a list of 3 numbers (m)" in msg
    assert "thrusters[1].position" in _err(lambda d: d["thrusters"][1].__setitem__("position", "aft"))
    assert "rigid_body.mass: must be > 0 (kg)" in _err(lambda d: d["rigid_body"].__setitem__("mass", -1))


def test_non_positive_definite_M_is_reported():
    msg = _err(lambda d: d["added_mass"].__setitem__("X_udot", 40.0))  # M_11 = 32 - 40 < 0
    assert "added_mass.X_udot: M = M_RB + M_A is not positive definite" in msg


def test_asymmetric_added_mass_and_unknown_keys():
    assert "must be symmetric" in _err(lambda d: d["added_mass"].__setitem__("K_vdot", 1.0))
    assert "drag.X_vv: unknown key" in _err(lambda d: d["drag"].__setitem__("X_vv", -1.0))
    assert "must be < 0" in _err(lambda d: d["drag"].__setitem__("X_uu", 4.05))


def test_yaml_1_2_floats_are_numbers(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("a: 1e2\nb: -1.16e2\nc: 3\n")
    assert load_yaml(p) == {"a": 100.0, "b": -116.0, "c": 3}


def test_unreadable_and_invalid_yaml(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_yaml(tmp_path / "nope.yaml")
    p = tmp_path / "bad.yaml"
    p.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_yaml(p)


def test_shipped_files_load():
    assert load_vehicle(MARES).name == "MARES"
    sc = load_scenario(ROOT / "configs" / "scenarios" / "constant_thrust.yaml")
    assert sc.duration > 0 and sc.command.shape == (4,)


def test_scenario_errors(tmp_path):
    src = yaml.safe_load((ROOT / "configs" / "scenarios" / "constant_thrust.yaml").read_text())
    src["vehicle"] = str(MARES)
    src["sensors"] = str(ROOT / "configs" / "sensors" / "default.yaml")
    bad = copy.deepcopy(src)
    bad["command"] = {"thrust": [1, 2, 3]}
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match=r"s.yaml: command.thrust: expected a list of 4 numbers"):
        load_scenario(p)
    bad = copy.deepcopy(src)
    bad["plant"]["actuator"] = "jets"
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match="plant.actuator: must be one of thrusters, ideal"):
        load_scenario(p)
    bad = copy.deepcopy(src)
    bad["vehicle"] = "missing.yaml"
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match="vehicle: file not found"):
        load_scenario(p)


def test_sensor_config_errors():
    cfg = load_yaml(ROOT / "configs" / "sensors" / "default.yaml")
    bad = copy.deepcopy(cfg)
    bad["beacon"]["dropout"] = 1.5
    with pytest.raises(ConfigError, match="beacon.dropout: must be <= 0.999"):
        build_sensors(Section(bad, "s.yaml"), 0)
    bad = copy.deepcopy(cfg)
    bad["sonar"] = {}
    with pytest.raises(ConfigError, match="sonar: unknown sensor"):
        build_sensors(Section(bad, "s.yaml"), 0)
    bad = copy.deepcopy(cfg)
    del bad["ins"]["gyro"]["bias_T"]
    with pytest.raises(ConfigError, match="ins.gyro.bias_T: missing key"):
        build_sensors(Section(bad, "s.yaml"), 0)
