"""Configuration: the YAML files load into valid frozen dataclasses; bad values are refused."""
from __future__ import annotations

import dataclasses
import math
import shutil
import subprocess
import sys

import pytest
import yaml

from hipwalk_control.core import params as P
from hipwalk_control.core.config import load_config
from hipwalk_control.core.param_schema import SCHEMA_FILE, FieldSpec
from source_tree import CONFIG_DIR


def test_the_shipped_configuration_loads_with_table_1_values():
    config = load_config(CONFIG_DIR)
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
    # Each kind of validator of parameters.schema.yaml, with its one-line reason:
    ("robot.knee_stop_stiffness_nm_per_rad", -1.0, "RobotParams.knee_stop_stiffness_nm_per_rad "
                                                   "must be >= 0, got -1.0"),
    ("robot.knee_stop_angle_rad", math.inf, "RobotParams.knee_stop_angle_rad must be finite"),
    ("actuator.critical_pressure_ratio", 1.2, "ActuatorParams.critical_pressure_ratio must be < 1"),
    ("actuator.heat_ratio", 0.9, "ActuatorParams.heat_ratio must be > 1"),
    ("control.realtime_priority", 100, "ControlParams.realtime_priority must be an integer in 0..99"),
    ("control.realtime_priority", True, "realtime_priority must be an integer"),
    ("sim.end_cap_restitution", 1.5, r"SimParams.end_cap_restitution must be in \[0, 1\], got 1.5"),
    ("gait.ramp_s", 31.0, "GaitTable.ramp_s must be at most 30 s, got 31.0"),
    ("gait.custom_omega_radps", 0.0, "GaitTable.custom_omega_radps must be > 0"),
    ("gaits.brisk.omega_radps", -1.0, "Gait.omega_radps must be > 0"),
    ("trajectory.lambda_per_s", "abc", "lambda_per_s must be > 0, got 'abc'"),
    ("sensors.pressure_max_pa", -1.0, "pressure_max_pa must exceed pressure_min_pa"),
])
def test_invalid_values_are_refused_with_their_reason(dotted, value, words):
    with pytest.raises(P.ConfigError, match=words.replace("(", r"\(")):
        load_config(CONFIG_DIR, overrides={dotted: value})


@pytest.fixture
def config_copy(tmp_path):
    """A writable copy of the configuration folder (values and schema)."""
    for name in (*P.CONFIG_FILES, SCHEMA_FILE):
        shutil.copy(CONFIG_DIR / name, tmp_path / name)
    return tmp_path


def test_unknown_and_missing_keys_are_errors(config_copy):
    robot = yaml.safe_load((config_copy / "robot.yaml").read_text())
    section = robot["/**"]["ros__parameters"]["robot"]
    section["upper_mass_kgg"] = section.pop("upper_mass_kg")
    (config_copy / "robot.yaml").write_text(yaml.safe_dump(robot))
    with pytest.raises(P.ConfigError, match="unknown key.*upper_mass_kgg"):
        load_config(config_copy)
    section.pop("upper_mass_kgg")
    (config_copy / "robot.yaml").write_text(yaml.safe_dump(robot))
    with pytest.raises(P.ConfigError, match="missing key.*upper_mass_kg"):
        load_config(config_copy)


def _edit_schema(folder, edit) -> None:
    path = folder / SCHEMA_FILE
    schema = yaml.safe_load(path.read_text())
    edit(schema)
    path.write_text(yaml.safe_dump(schema, sort_keys=False))


@pytest.mark.parametrize("edit, words", [
    (lambda s: s["robot"].pop("upper_mass_kg"), "no entry for the field RobotParams.upper_mass_kg"),
    (lambda s: s["robot"].update(shin_mass_kg={"type": "double", "unit": "kg",
                                               "description": "a mass"}),
     "no field RobotParams.shin_mass_kg for the entry"),
    (lambda s: s.update(arms={"reach_m": {"type": "double", "unit": "m", "description": "reach"}}),
     "section\\(s\\) arms describe no configuration"),
    (lambda s: s.update(arms={}), "arms: declares no parameter"),
    (lambda s: s["robot"]["upper_mass_kg"].update(type="int"), "upper_mass_kg: type int"),
    (lambda s: s["robot"]["upper_mass_kg"].pop("description"), "upper_mass_kg: no description"),
    (lambda s: s["robot"]["upper_mass_kg"].pop("unit"), "upper_mass_kg: a number needs a unit"),
    (lambda s: s["robot"]["upper_mass_kg"].update(validation={"gt": [0]}), "unknown validator 'gt'"),
    (lambda s: s["trajectory"]["leg_model"]["validation"].update({"one_of<>": [["physical"]]}),
     "trajectory.leg_model: one_of<> must list physical, paper"),
    (lambda s: s["gait"]["ramp_s"]["validation"].update({"lt_eq<>": [20]}), "lt_eq<> must be \\[30\\]"),
    # The sections owned elsewhere are there; a default the entry's validation refuses is not.
    (lambda s: s["runtime"]["realtime_priority"].update(default_value=120),
     "runtime.realtime_priority: default_value refused: runtime.realtime_priority must be an "
     "integer in 0..99, got 120"),
])
def test_the_schema_declares_exactly_the_fields(config_copy, edit, words):
    _edit_schema(config_copy, edit)
    with pytest.raises(P.ConfigError, match=words):
        load_config(config_copy)


def test_a_missing_schema_is_an_error(config_copy):
    (config_copy / SCHEMA_FILE).unlink()
    with pytest.raises(P.ConfigError, match="missing parameter schema"):
        load_config(config_copy)


def test_the_range_comes_from_the_schema(config_copy):
    _edit_schema(config_copy, lambda s: s["force"]["kv_npers"].update(validation={"gt<>": [5000]}))
    with pytest.raises(P.ConfigError, match="ForceGains.kv_npers must be > 5000, got 3000.0"):
        load_config(config_copy)


def test_kernel_params_mirror_the_dataclass():
    config = load_config(CONFIG_DIR)
    robot = P.kernel_params(config.robot)
    assert robot.upper_length_m == config.robot.upper_length_m
    act = P.kernel_params(config.actuator)
    assert act.annulus_area_m2 == pytest.approx(config.actuator.piston_area_m2 - config.actuator.rod_area_m2)
    gains = P.kernel_params(config.trajectory)
    assert gains.leg_model_id == P.LEG_MODEL_IDS[config.trajectory.leg_model]


def test_a_kernel_type_is_found_by_name_before_any_kernel_view_was_made():
    # numba's cache unpickles a cached kernel's argument types by name, in a process
    # that may not have made them yet.
    script = ("import pickle\n"
              "from hipwalk_control.core import params\n"
              "kind = pickle.loads(pickle.dumps(params.ForceGainsK))\n"
              "print(' '.join(kind._fields))\n")
    fields = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            check=True).stdout.split()
    assert fields == list(P.kernel_params(load_config(CONFIG_DIR).force)._fields)
    with pytest.raises(AttributeError):
        P.NoSuchParamsK  # noqa: B018


@pytest.mark.parametrize("validation, kind, value, words", [
    ({"gt<>": [0]}, "int", 0, "x.n must be a positive integer, got 0"),
    ({"gt<>": [0]}, "int", 2.5, "x.n must be a positive integer, got 2.5"),
    ({"lt_eq<>": [50]}, "int", 51, "x.n must be <= 50, got 51"),
    ({"gt_eq<>": [1]}, "int", True, "x.n must be an integer >= 1, got True"),
    ({"not_empty<>": None}, "string", "", "x.n must be a non-empty string, got ''"),
    ({"unique<>": None}, "int_array", (1, 1), "x.n must hold distinct values, got \\(1, 1\\)"),
    ({"lower_element_bounds<>": [0]}, "int_array", [2, -1],
     "x.n must hold values >= 0, got \\[2, -1\\]"),
])
def test_the_validators_refuse_in_one_line(validation, kind, value, words):
    spec = FieldSpec(name="n", type=kind, unit="1", description="n",
                     validation=tuple((k, tuple(v or ())) for k, v in validation.items()))
    with pytest.raises(P.ConfigError, match=words):
        spec.check("x", value)
    spec.check("x", {"int": 5, "string": "a", "int_array": [0, 3]}[kind])
