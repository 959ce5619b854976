"""The layout shows the architecture (docs/ARCHITECTURE.md), and these tests keep it so.

Every module of a Python package lives in ``core/`` (imports no ROS), ``ros/``
(nodes and rclpy helpers) or ``tools/`` (command-line programs); packages depend one
way, msgs <- control <- sim <- driver <- bringup; no module imports itself back
through others, lazy imports inside functions included. Imports are read from the
source with ``ast``, nothing is imported.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Lower packages first: a package may import only itself and those before it.
PACKAGE_ORDER = ("hipwalk_control", "hipwalk_sim", "hipwalk_driver", "hipwalk_bringup")
LAYERS = ("core", "ros", "tools")
#: What a core module may not import: the ROS client library and its generated types.
ROS_MODULES = ("rclpy", "rosidl_runtime_py", "rosidl_parser", "hipwalk_msgs", "std_msgs",
               "std_srvs", "builtin_interfaces", "rosgraph_msgs", "rcl_interfaces", "launch",
               "launch_ros", "ament_index_python")
MAX_MODULE_LINES = 600


def _modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the four Python packages (not their tests)."""
    found = {}
    for package in PACKAGE_ORDER:
        base = ROOT / "src" / package
        for path in sorted((base / package).rglob("*.py")):
            parts = path.relative_to(base).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports, at any depth of its code (dotted, absolute)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.add(module)
            # "from pkg.core import params" imports the module pkg.core.params
            out.update(f"{module}.{alias.name}" for alias in node.names
                       if f"{module}.{alias.name}" in MODULES)
    return out


IMPORTS = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(name: str) -> str | None:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else None


def _hipwalk_targets(name: str) -> set[str]:
    """The project's modules that ``name`` imports (package __init__ files left out)."""
    return {target for target in IMPORTS[name]
            if target in MODULES and _layer(target) is not None and target != name}


def test_every_module_lives_in_core_ros_or_tools():
    misplaced = [name for name in MODULES
                 if name not in PACKAGE_ORDER and _layer(name) not in LAYERS]
    assert misplaced == []


@pytest.mark.parametrize("name", [n for n in MODULES if _layer(n) == "core"])
def test_a_core_module_imports_no_ros_and_no_shell(name):
    forbidden = sorted(target for target in IMPORTS[name]
                       if target.split(".")[0] in ROS_MODULES
                       or (target in MODULES and _layer(target) in ("ros", "tools")))
    assert forbidden == [], f"{name} imports {forbidden}"


@pytest.mark.parametrize("name", [n for n in MODULES if _layer(n) == "ros"])
def test_the_ros_shell_does_not_import_tools(name):
    assert [t for t in _hipwalk_targets(name) if _layer(t) == "tools"] == []


@pytest.mark.parametrize("name", list(MODULES))
def test_packages_depend_one_way(name):
    own = PACKAGE_ORDER.index(name.split(".")[0])
    upward = sorted(target for target in IMPORTS[name]
                    if target.split(".")[0] in PACKAGE_ORDER
                    and PACKAGE_ORDER.index(target.split(".")[0]) > own)
    assert upward == [], f"{name} imports the higher package(s) {upward}"


def test_no_import_cycle_lazy_imports_included():
    graph = {name: _hipwalk_targets(name) for name in MODULES}
    cycles = []
    state: dict[str, int] = {}  # 1 on the current path, 2 done

    def visit(name: str, path: list[str]) -> None:
        state[name] = 1
        for target in sorted(graph[name]):
            if state.get(target) == 1:
                cycles.append(path[path.index(target):] + [target])
            elif target not in state:
                visit(target, path + [target])
        state[name] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    assert cycles == [], "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_no_module_is_a_grab_bag_of_more_than_600_lines():
    long = {name: n for name, path in MODULES.items()
            if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES}
    assert long == {}


def test_the_checks_see_a_cycle_and_a_ros_import(tmp_path):
    """The import reader finds what the rules are about (a check that cannot fail is none)."""
    source = tmp_path / "m.py"
    source.write_text("def f():\n    import rclpy\n    from hipwalk_control.core import params\n")
    found = _imports("hipwalk_control.core." + source.stem, source)
    assert "rclpy" in found and "hipwalk_control.core.params" in found
