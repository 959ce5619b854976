"""The configuration modules: no import cycle (lazy imports counted), no folder discovery."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

import hipwalk_control
from hipwalk_control.core import config_location, params
from hipwalk_control.core.config import load_config
from hipwalk_control.core.passive_gait import main as passive_gait_main
from hipwalk_control.ros.ros_params import descriptor, field_spec
from hipwalk_control.core.config import read_schema
from source_tree import CONFIG_DIR

PACKAGE = Path(hipwalk_control.__file__).resolve().parent


def _imports(path: Path) -> set[str]:
    """Every hipwalk_control module ``path`` imports, at the top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return found


def _graph() -> dict[str, set[str]]:
    modules = {"hipwalk_control." + ".".join(p.relative_to(PACKAGE).with_suffix("").parts): p
               for p in PACKAGE.rglob("*.py") if p.name != "__init__.py"}
    return {name: {m for m in _imports(path) if m in modules and m != name}
            for name, path in modules.items()}


def test_no_module_of_hipwalk_control_is_in_an_import_cycle():
    graph = _graph()
    # Depth-first search for a back edge; the path names the cycle.
    state: dict[str, int] = {}

    def visit(name: str, path: list[str]) -> None:
        state[name] = 1
        for target in sorted(graph[name]):
            if state.get(target) == 1:
                cycle = path[path.index(target):] + [target] if target in path else [name, target]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if target not in state:
                visit(target, path + [target])
        state[name] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])


def test_params_knows_nothing_of_the_gait_solver_or_of_ros():
    graph = _graph()
    for name in ("params", "param_schema", "rcl_values", "config_location"):
        targets = graph[f"hipwalk_control.core.{name}"]
        assert "hipwalk_control.core.passive_gait" not in targets, name
        assert not any(".ros." in t or ".tools." in t for t in targets), name
        assert "rclpy" not in _imports(PACKAGE / "core" / f"{name}.py")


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
    lam = descriptor(field_spec(schema, "trajectory.lambda_per_s"), "trajectory")
    assert lam.description.endswith("[1/s]") and lam.additional_constraints == "> 0"
    assert lam.floating_point_range[0].from_value == 0.0
    omega = descriptor(field_spec(schema, "gaits.brisk.omega_radps"), "gaits")
    assert omega.description.startswith("theta1d angular frequency") and not omega.floating_point_range
    name = descriptor(field_spec(schema, "gait.name"), "gait")
    assert "one of stroll, average, brisk, custom, passive" == name.additional_constraints


def test_the_passive_gait_tool_refuses_a_bad_slope_in_one_line(capsys):
    assert passive_gait_main(["--slope", "0.5", "--config-dir", str(CONFIG_DIR)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "slope_rad must be in (0, 0.3) rad, got 0.5" in err
