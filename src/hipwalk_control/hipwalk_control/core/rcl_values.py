"""Command-line parameter values (``-p NAME:=VALUE``) read as a ROS 2 node reads them.

bringup and the recorder check the configuration the nodes will build before
they start anything: the ``-p`` items must be valued exactly as rcl values
them. Nothing in this module imports ROS.
"""
from __future__ import annotations

import math
import re
import sys
from fractions import Fraction
from typing import Any

import yaml

from hipwalk_control.core.params import SECTIONS, ConfigError


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


# rcl (ROS 2's C client library) reads a -p value as YAML, but types a plain
# scalar by its own rules, not by YAML's: "1e3", "nan" and "inf" are doubles,
# "010" is octal, "y" is true, "1_000", "null" and "~" are strings, and an
# overflowing number is a string. A node's parameter is what rcl made of it, so
# bringup's check before it starts anything must read the value the same way.

_RCL_TRUE = frozenset(("Y", "y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"))
_RCL_FALSE = frozenset(("N", "n", "no", "No", "NO", "false", "False", "FALSE", "off", "Off",
                        "OFF"))
#: C's strtoll(value, 0): decimal, 0x hexadecimal, 0 octal.
_C_INTEGER = re.compile(r"[+-]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")
#: C's strtod: decimal, hexadecimal (0x1.8p3), inf, infinity, nan, nan(chars).
_C_DOUBLE = re.compile(r"[+-]?((\d+\.?\d*|\.\d+)([eE][+-]?\d+)?"
                       r"|0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)([pP][+-]?\d+)?"
                       r"|inf(inity)?|nan(\([0-9A-Za-z_]*\))?)", re.IGNORECASE)
#: YAML's own spellings of infinity and NaN, which rcl accepts besides strtod's.
_YAML_SPECIAL = {f"{sign}.{word}": value for sign, factor in (("", 1.0), ("+", 1.0), ("-", -1.0))
                 for word, value in (("inf", factor * math.inf), ("Inf", factor * math.inf),
                                     ("INF", factor * math.inf))}
_YAML_SPECIAL.update({".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan})


def _rcl_scalar(text: str) -> bool | int | float | str:
    """A plain scalar typed as rcl types it: bool, int64, double, else the string itself."""
    if text in _RCL_TRUE:
        return True
    if text in _RCL_FALSE:
        return False
    if _C_INTEGER.fullmatch(text):
        digits = text.lstrip("+-")
        base = 16 if digits[:2] in ("0x", "0X") else 8 if digits.startswith("0") else 10
        value = int(digits, base) * (-1 if text.startswith("-") else 1)
        if -2 ** 63 <= value < 2 ** 63:
            return value  # else strtoll overflows and rcl tries a double
    if text in _YAML_SPECIAL:
        return _YAML_SPECIAL[text]
    if _C_DOUBLE.fullmatch(text) and "_" not in text:
        body = text.lstrip("+-")
        if body[:3].lower() in ("inf", "nan"):
            return float(text) if body[:3].lower() == "inf" else math.nan
        exact = _exact_value(text)
        try:
            value = float(exact)
        except OverflowError:
            return text
        # strtod reports overflow, and an underflow that is not exact (ERANGE): rcl
        # then keeps the string.
        if math.isinf(value) or (abs(value) < sys.float_info.min and Fraction(value) != exact):
            return text
        return value
    return text


def _exact_value(text: str) -> Fraction:
    """The exact number a decimal or hexadecimal (``0x1.8p3``) floating literal writes."""
    body = text.lstrip("+-")
    sign = -1 if text.startswith("-") else 1
    if body[:2] not in ("0x", "0X"):
        return sign * Fraction(body)
    mantissa, _, exponent = body[2:].lower().partition("p")
    whole, _, fraction = mantissa.partition(".")
    digits = int(whole + fraction or "0", 16)
    return sign * Fraction(digits, 16 ** len(fraction)) * Fraction(2) ** int(exponent or "0")


class _RclValueLoader(yaml.SafeLoader):
    """Composes a -p value; a plain scalar keeps the tag ``!plain`` (typed by :func:`_rcl_scalar`)."""

    def resolve(self, kind, value, implicit):  # noqa: D102 - PyYAML's hook
        if kind is yaml.ScalarNode and implicit[0]:
            return "!plain"
        return super().resolve(kind, value, implicit)


def _rcl_node_value(node: yaml.Node, where: str) -> Any:
    if isinstance(node, yaml.ScalarNode):
        explicit_string = node.tag == "tag:yaml.org,2002:str" and node.style is None  # !!str 5
        if node.style in ("'", '"') or explicit_string:
            return node.value
        _require(node.value != "", f"{where}: no value")
        return _rcl_scalar(node.value)
    if isinstance(node, yaml.SequenceNode):
        _require(len(node.value) > 0, f"{where}: no value (an empty list)")
        _require(all(isinstance(item, yaml.ScalarNode) for item in node.value),
                 f"{where}: a list of lists is not a parameter value")
        items = [_rcl_node_value(item, where) for item in node.value]
        _require(len({type(item) for item in items}) == 1,
                 f"{where}: the items of a list must be of one type (bool, integer, double "
                 f"or string), got {items!r}")
        return items
    raise ConfigError(f"{where}: a mapping is not a parameter value")


def ros_parameter_value(text: str, where: str = "value") -> Any:
    """The value a node gets for ``-p name:=text``, as rcl reads it.

    Parameters
    ----------
    text : str
        What follows ``:=``.
    where : str
        Names the value in an error (e.g. ``-p trajectory.lambda_per_s:=abc``).

    Returns
    -------
    bool, int, float, str or list
        A quoted scalar is a string; a plain one is typed by rcl's rules
        (see above); a list holds items of one type.

    Raises
    ------
    ConfigError
        One line: rcl refuses the value (not YAML, empty, a mapping, a list
        of mixed types).
    """
    try:
        node = yaml.compose(text, Loader=_RclValueLoader)
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{where}: not a valid value ({problem})") from None
    _require(node is not None, f"{where}: no value")
    return _rcl_node_value(node, where)


#: The first part of a configuration parameter's name (``trajectory.lambda_per_s``).
CONFIG_PREFIXES = frozenset(SECTIONS) | {"gait", "gaits"}


def parameter_overrides(items: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """The configuration keys among ``-p NAME:=VALUE`` items, valued as a node gets them.

    Items that name no configuration key (``use_sim_time``, ``timing_mode``,
    ``driver.port``) are a node's own and left out; pass the result to
    :func:`hipwalk_control.core.config.load_config` as ``overrides`` to validate the configuration the
    nodes will build.

    Raises
    ------
    ConfigError
        One line: an item without ``:=``, or a value rcl would refuse
        (:func:`ros_parameter_value`).
    """
    overrides: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition(":=")
        _require(bool(sep) and bool(name), f"-p {item}: expected NAME:=VALUE")
        if "." in name and name.split(".", 1)[0] in CONFIG_PREFIXES:
            overrides[name] = ros_parameter_value(text, f"-p {item}")
    return overrides
