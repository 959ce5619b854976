"""A node's own parameters (not a configuration file's): declared from the schema.

``sim_node``'s ``timing_mode`` or ``duration_s``, ``driver_node``'s ``autostart``,
``trajectory_node``'s ``mirror_gait``: how one node runs, set on its command line
(``sim_node --ros-args -p duration_s:=5``) or by bringup. Their type, unit,
validation, description and default are the ``nodes.<node>`` section of
parameters.schema.yaml (src/hipwalk_bringup/config/parameters.schema.yaml,
docs/parameters.md); the node names what it reads, and the two must agree.
Each is declared under its plain name with the descriptor
:func:`hipwalk_control.ros.ros_params.descriptor` makes of its entry
(``ros2 param describe``) and read once, at start-up.
"""
from __future__ import annotations

import numbers
from typing import Any, Sequence

from rclpy.node import Node
from rclpy.parameter import Parameter

from hipwalk_control.core.config import Schema, read_schema
from hipwalk_control.core.param_schema import FieldSpec
from hipwalk_control.core.params import ConfigError
from hipwalk_control.ros.config_location import config_dir
from hipwalk_control.ros.ros_params import descriptor

SECTION = "nodes"
#: The parameter type of an empty array default (rclpy cannot infer it from []).
_EMPTY_ARRAY = {"string_array": Parameter.Type.STRING_ARRAY,
                "int_array": Parameter.Type.INTEGER_ARRAY}


def declared_default(spec: FieldSpec) -> Any:
    """What to declare a schema entry with: its default, or for an empty array the
    array's type (rclpy cannot infer a type from [])."""
    if spec.type in _EMPTY_ARRAY and not spec.default_value:
        return _EMPTY_ARRAY[spec.type]
    return spec.default_value


def node_specs(node_name: str, reads: Sequence[str], schema: Schema | None = None
               ) -> dict[str, FieldSpec]:
    """The schema entries of ``node_name``'s own parameters.

    Raises
    ------
    ConfigError
        One line: the section ``nodes.<node_name>`` does not declare exactly ``reads``.
    """
    schema = read_schema(config_dir()) if schema is None else schema
    section = f"{SECTION}.{node_name}"
    specs = dict(schema.get(section, {}))
    missing = [name for name in reads if name not in specs]
    extra = [name for name in specs if name not in reads]
    if missing or extra:
        raise ConfigError(f"parameters.schema.yaml: {section}: "
                          + "; ".join(part for part in (
                              f"no entry for {', '.join(missing)}" if missing else "",
                              f"{', '.join(extra)} not read by the node" if extra else "")
                              if part))
    return specs


def _typed(where: str, spec: FieldSpec, value: Any) -> Any:
    """``value`` as the schema's type (an integer is a good double); ConfigError if it is not."""
    if spec.type in _EMPTY_ARRAY:
        if not isinstance(value, (list, tuple)) and not hasattr(value, "tolist"):
            raise ConfigError(f"{where} must be an array, got {value!r}")
        value = list(value.tolist() if hasattr(value, "tolist") else value)
        kind = str if spec.type == "string_array" else int
        if not all(isinstance(v, kind) and not isinstance(v, bool) for v in value):
            raise ConfigError(f"{where} must hold {'strings' if kind is str else 'integers'}, "
                              f"got {value!r}")
        return value
    if spec.type == "double" and isinstance(value, numbers.Real) and not isinstance(value, bool):
        return float(value)
    kind = {"int": int, "bool": bool, "string": str}.get(spec.type)
    if kind is not None and (not isinstance(value, kind)
                             or (kind is int and isinstance(value, bool))):
        raise ConfigError(f"{where} must be {'an' if kind is int else 'a'} "
                          f"{spec.type}, got {value!r}")
    return value


def declare_node_parameters(node: Node, node_name: str, reads: Sequence[str],
                            read_only: bool, schema: Schema | None = None) -> dict[str, Any]:
    """Declare ``node_name``'s own parameters on ``node`` and return their checked values.

    Parameters
    ----------
    node : Node
        The node.
    node_name : str
        Its schema section, ``nodes.<node_name>``.
    reads : sequence of str
        The parameters the node reads (the schema must declare exactly these).
    read_only : bool
        Typed statically and read-only (rcl refuses a later set); False: dynamic
        typing, so ``-p duration_s:=5`` (an integer) is as good as 5.0.
    schema : Mapping, optional
        :func:`hipwalk_control.core.config.read_schema` (read when not given).

    Returns
    -------
    dict
        Parameter name -> value, of the schema's type.

    Raises
    ------
    ConfigError
        One line: the schema and ``reads`` disagree, or a value is of the wrong
        type or refused by the schema's validation.
    """
    values = {}
    for name, spec in node_specs(node_name, reads, schema).items():
        node.declare_parameter(name, declared_default(spec),
                               descriptor(spec, ranged=False, read_only=read_only))
        value = _typed(f"{node_name}.{name}", spec, node.get_parameter(name).value)
        spec.check(node_name, value)
        values[name] = value
    return values
