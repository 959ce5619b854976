"""The configuration: the loader takes its folder, one module resolves it (cycles: tests/test_layout.py)."""
from __future__ import annotations

from pathlib import Path

import pytest

import hipwalk_control
from hipwalk_control.core import params
from hipwalk_control.ros import config_location
from hipwalk_control.core.config import load_config
from hipwalk_control.tools.passive_gait import main as passive_gait_main
from hipwalk_control.ros.ros_params import descriptor, field_spec
from hipwalk_control.core.config import read_schema
from source_tree import CONFIG_DIR

PACKAGE = Path(hipwalk_control.__file__).resolve().parent


def test_the_loader_takes_the_folder_and_looks_for_none():
    with pytest.raises(TypeError):
        load_config()  # the folder is an argument, not discovered
    assert not hasattr(params, "default_config_dir")


def test_the_folder_is_resolved_in_one_place(monkeypatch, tmp_path):
    monkeypatch.setenv(config_location.CONFIG_DIR_ENV, str(tmp_path))
    assert config_location.config_dir() == tmp_path
    assert config_location.config_dir(CONFIG_DIR) == CONFIG_DIR  # an explicit option wins


def test_ros_descriptors_come_from_the_schema():
    schema = read_schema(CONFIG_DIR)
    lam = descriptor(field_spec(schema, "trajectory.lambda_per_s"), ranged=True)
    assert lam.description.endswith("[1/s]") and lam.additional_constraints == "> 0"
    assert lam.floating_point_range[0].from_value == 0.0
    omega = descriptor(field_spec(schema, "gaits.brisk.omega_radps"), ranged=False)
    assert omega.description.startswith("theta1d angular frequency") and not omega.floating_point_range
    name = descriptor(field_spec(schema, "gait.name"), ranged=True)
    assert "one of stroll, average, brisk, custom, passive" == name.additional_constraints


def test_the_passive_gait_tool_refuses_a_bad_slope_in_one_line(capsys):
    assert passive_gait_main(["--slope", "0.5", "--config-dir", str(CONFIG_DIR)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "slope_rad must be in (0, 0.3) rad, got 0.5" in err
