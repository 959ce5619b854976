"""ROS parameters from the configuration dataclasses (the nodes' one bridge).

Every field of the configuration sections a node uses is declared as a ROS
parameter ``section.field`` with a descriptor made from its entry in
``parameters.schema.yaml`` (the one declaration: description and unit,
constraints as text, and for a number of a flat section with a lower bound a
floating-point range). Defaults come from the installed YAML files
(:func:`hipwalk_control.ros.config_location.config_dir`), so
``--ros-args --params-file <yaml>`` and ``-p section.field:=value`` override
them as usual.

Values are validated by building the frozen dataclasses
(:func:`hipwalk_control.core.config.config_from_sections`, against the
schema): at start-up an invalid value stops the node with a one-line reason;
at run time a change is accepted only if the whole configuration it yields
is valid, and is then handed to the node's ``apply`` callback.
"""
from __future__ import annotations

import copy
from typing import Any, Callable, Iterable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from hipwalk_control.core import params as P
from hipwalk_control.core.config import Schema, config_from_sections, read_schema
from hipwalk_control.ros.config_location import config_dir
from hipwalk_control.core.param_schema import EACH_GAIT, FieldSpec

#: Upper end of the range of a number bounded only below (rcl ranges are closed).
RANGE_TOP = 1.0e12


def field_spec(schema: Schema, dotted: str) -> FieldSpec:
    """The schema entry of the parameter ``dotted`` (``gaits.brisk.omega_radps``: the gaits' entry)."""
    section, _, name = dotted.rpartition(".")
    if section.startswith("gaits.") and section != "gaits.passive":
        section = f"gaits.{EACH_GAIT}"
    return schema[section][name]


def descriptor(spec: FieldSpec, ranged: bool, read_only: bool = False) -> ParameterDescriptor:
    """The ROS descriptor of one schema entry (the one helper of every node's parameters).

    Parameters
    ----------
    spec : FieldSpec
        The entry (:func:`field_spec`).
    ranged : bool
        A double with a lower bound gets a floating-point range up to
        :data:`RANGE_TOP` (the flat sections of
        :data:`hipwalk_control.core.params.SECTIONS` and the driver's; the
        gait tables none: their values reach the validator and its one-line
        reason). The range is never narrower than the schema's validation,
        so a refused value is refused with the schema's reason.
    read_only : bool
        A parameter read once at start-up (the runtime parameters): typed
        statically, and an int with ``bounds<>`` gets that integer range
        (rcl refuses a value outside).

    The description carries the unit.
    """
    unit = f" [{spec.unit}]" if spec.unit not in ("", "1") else ""
    result = ParameterDescriptor(description=spec.description + unit,
                                 additional_constraints=spec.constraints(),
                                 read_only=read_only, dynamic_typing=not read_only)
    if spec.type == "double" and ranged and spec.lower_bound is not None:
        result.floating_point_range = [FloatingPointRange(
            from_value=spec.lower_bound, to_value=RANGE_TOP, step=0.0)]
    if read_only and spec.integer_bounds is not None:
        low, high = spec.integer_bounds
        result.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
    return result


def _sections_to_flat(sections: dict[str, Any], prefixes: Iterable[str]) -> dict[str, Any]:
    flat: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for key, sub in value.items():
                walk(f"{prefix}.{key}" if prefix else key, sub)
        else:
            flat[prefix] = value

    for prefix in prefixes:
        walk(prefix, sections[prefix])
    return flat


class ConfigParameters:
    """Declares a node's configuration parameters and keeps them valid.

    Parameters
    ----------
    node
        The node that owns the parameters.
    sections
        Configuration sections the node uses (e.g. ``("robot", "trajectory")``);
        the remaining sections keep their YAML values.
    apply
        Called with the new :class:`~hipwalk_control.core.params.Config` after a
        valid run-time change.
    """

    def __init__(self, node: Node, sections: Iterable[str],
                 apply: Callable[[P.Config], None] | None = None) -> None:
        self._node = node
        self._apply = apply
        directory = config_dir()
        self._schema = read_schema(directory)
        self._sections = P.load_sections([directory / f for f in P.CONFIG_FILES])
        self._names = tuple(sections)
        for dotted, default in _sections_to_flat(self._sections, self._names).items():
            spec = field_spec(self._schema, dotted)
            node.declare_parameter(dotted, default,
                                   descriptor(spec, ranged=dotted.partition(".")[0] in P.SECTIONS))
        # Read back what --params-file and -p set, then validate the whole.
        for dotted in _sections_to_flat(self._sections, self._names):
            P.apply_override(self._sections, dotted, node.get_parameter(dotted).value)
        self.config = config_from_sections(self._sections, self._schema)  # raises ConfigError
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._applied)

    def _candidate(self, changes: list[Parameter]) -> tuple[dict[str, Any], P.Config]:
        sections = copy.deepcopy(self._sections)
        for change in changes:
            if change.name.split(".", 1)[0] in self._names:
                P.apply_override(sections, change.name, change.value)
        return sections, config_from_sections(sections, self._schema)

    def _validate(self, changes: list[Parameter]) -> SetParametersResult:
        try:
            self._candidate(changes)
        except (P.ConfigError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _applied(self, changes: list[Parameter]) -> None:
        if not any(c.name.split(".", 1)[0] in self._names for c in changes):
            return
        self._sections, self.config = self._candidate(changes)
        names = ", ".join(f"{c.name}={c.value}" for c in changes)
        self._node.get_logger().info(f"parameters changed: {names}")
        if self._apply is not None:
            self._apply(self.config)
