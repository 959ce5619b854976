"""ROS parameters from the configuration dataclasses (the nodes' one bridge).

Every field of the configuration sections a node uses is declared as a ROS
parameter ``section.field`` with a descriptor: its description is the
comment beside the key in the YAML file (the one source), and fields that
the dataclasses require to be non-negative get a range. Defaults come from
the installed YAML files, so ``--ros-args --params-file <yaml>`` and
``-p section.field:=value`` override them as usual.

Values are validated by building the frozen dataclasses
(:func:`hipwalk_control.core.params.config_from_sections`): at start-up an invalid
value stops the node with a one-line reason; at run time a change is
accepted only if the whole configuration it yields is valid, and is then
handed to the node's ``apply`` callback.
"""
from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import Any, Callable, Iterable

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from hipwalk_control.core import params as P

_KEY = re.compile(r"^(?P<indent>\s*)(?P<key>[A-Za-z_][\w]*):(?P<rest>.*)$")


def yaml_descriptions(config_dir: Path) -> dict[str, str]:
    """Dotted key -> the comment written beside it in the YAML files."""
    descriptions: dict[str, str] = {}
    for name in P.CONFIG_FILES:
        stack: list[tuple[int, str]] = []
        for line in (config_dir / name).read_text(encoding="utf-8").splitlines():
            match = _KEY.match(line)
            if not match:
                continue
            indent = len(match["indent"])
            while stack and stack[-1][0] >= indent:
                stack.pop()
            stack.append((indent, match["key"]))
            rest = match["rest"]
            if "#" in rest:
                keys = [k for _, k in stack if k not in ("/**", "ros__parameters")]
                descriptions[".".join(keys)] = rest.split("#", 1)[1].strip()
    return descriptions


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
        config_dir = P.default_config_dir()
        self._sections = P.load_sections([config_dir / f for f in P.CONFIG_FILES])
        self._names = tuple(sections)
        descriptions = yaml_descriptions(config_dir)
        P.load_config(config_dir)  # records which fields are non-negative
        for dotted, default in _sections_to_flat(self._sections, self._names).items():
            descriptor = ParameterDescriptor(
                description=descriptions.get(dotted, dotted), dynamic_typing=True)
            section, _, field = dotted.partition(".")
            if field in P.NON_NEGATIVE_FIELDS.get(section, ()):
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=0.0, to_value=1.0e12, step=0.0)]
            node.declare_parameter(dotted, default, descriptor)
        # Read back what --params-file and -p set, then validate the whole.
        for dotted in _sections_to_flat(self._sections, self._names):
            P.apply_override(self._sections, dotted, node.get_parameter(dotted).value)
        self.config = P.config_from_sections(self._sections)  # raises ConfigError
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._applied)

    def _candidate(self, changes: list[Parameter]) -> tuple[dict[str, Any], P.Config]:
        sections = copy.deepcopy(self._sections)
        for change in changes:
            if change.name.split(".", 1)[0] in self._names:
                P.apply_override(sections, change.name, change.value)
        return sections, P.config_from_sections(sections)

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
