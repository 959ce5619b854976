"""Configuration: the YAML files load into valid frozen dataclasses; bad values are refused."""
from __future__ import annotations

import dataclasses
import math
import shutil

import pytest
import yaml

from hipwalk_control.core import params as P
from hipwalk_control.ros.ros_params import yaml_descriptions


def test_the_shipped_configuration_loads_with_table_1_values():
    config = P.load_config()
    assert config.robot.upper_length_m == 0.408 and config.robot.lower_mass_kg == 0.22
    assert {g: config.gaits.get(g).omega_radps for g in ("stroll", "average", "brisk")} == \
        pytest.approx({"stroll": math.pi / 2, "average": math.pi, "brisk": 2 * math.pi})
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.robot.upper_mass_kg = 1.0


@pytest.mark.parametrize("dotted, value, words", [
    ("trajectory.lambda_per_s", 0.0, "lambda_per_s must be > 0"),
    ("trajectory.boundary_layer_radps", -0.1, "boundary_layer_radps must be > 0"),
    ("gait.name", "sprint", "unknown gait 'sprint'"),
    ("trajectory.leg_model", "rigid", "unknown leg model"),
    ("actuator.rod_m", 0.02, "rod_m must be smaller than bore_m"),
    ("force.kv_npers", float("nan"), "kv_npers must be > 0"),
    ("sensors.adc_bits", 0, "adc_bits"),
    ("control.foreign_valve_commands", "ignore", "foreign_valve_commands must be one of report"),
])
def test_invalid_values_are_refused_with_their_reason(dotted, value, words):
    with pytest.raises(P.ConfigError, match=words.replace("(", r"\(")):
        P.load_config(overrides={dotted: value})


def test_unknown_and_missing_keys_are_errors(tmp_path):
    source = P.default_config_dir()
    for name in P.CONFIG_FILES:
        shutil.copy(source / name, tmp_path / name)
    robot = yaml.safe_load((tmp_path / "robot.yaml").read_text())
    section = robot["/**"]["ros__parameters"]["robot"]
    section["upper_mass_kgg"] = section.pop("upper_mass_kg")
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(robot))
    with pytest.raises(P.ConfigError, match="unknown key.*upper_mass_kgg"):
        P.load_config(tmp_path)
    section.pop("upper_mass_kgg")
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(robot))
    with pytest.raises(P.ConfigError, match="missing key.*upper_mass_kg"):
        P.load_config(tmp_path)


def test_every_parameter_has_a_description_in_the_yaml():
    descriptions = yaml_descriptions(P.default_config_dir())
    flat = P.flatten(P.load_config())
    missing = [name for name in flat if not descriptions.get(name)]
    assert not missing, f"parameters without a YAML comment: {missing}"


def test_kernel_params_mirror_the_dataclass():
    config = P.load_config()
    robot = P.kernel_params(config.robot)
    assert robot.upper_length_m == config.robot.upper_length_m
    act = P.kernel_params(config.actuator)
    assert act.annulus_area_m2 == pytest.approx(config.actuator.piston_area_m2 - config.actuator.rod_area_m2)
    gains = P.kernel_params(config.trajectory)
    assert gains.leg_model_id == P.LEG_MODEL_IDS[config.trajectory.leg_model]
