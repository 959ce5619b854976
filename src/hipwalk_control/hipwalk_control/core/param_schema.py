"""The declared parameter schema (``parameters.schema.yaml``) and the checks it defines.

The schema file sits in the configuration folder beside the value files
(``src/hipwalk_bringup/config/parameters.schema.yaml``): per parameter its
type, unit, description and validators, in the layout of
generate_parameter_library. This module reads it and checks values against
it; which dataclass a schema section describes is
:mod:`hipwalk_control.core.config`'s business. Nothing here imports ROS.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from hipwalk_control.core.params import ConfigError, read_yaml

SCHEMA_FILE = "parameters.schema.yaml"
TYPES = ("double", "int", "bool", "string", "int_array", "string_array")
#: Schema key standing for every named gait of the ``gaits`` table.
EACH_GAIT = "__each_gait"
#: Schema key standing for every leg slot (``leg0``, ``leg1``) of ``driver.calibration``.
EACH_LEG = "__each_leg"
#: Validators whose argument is one bound (value <op> bound).
_COMPARISONS = {
    "gt<>": (">", lambda v, b: v > b),
    "gt_eq<>": (">=", lambda v, b: v >= b),
    "lt<>": ("<", lambda v, b: v < b),
    "lt_eq<>": ("at most", lambda v, b: v <= b),
}
#: Validators that take no argument.
_NO_ARGUMENT = ("finite<>", "not_empty<>", "unique<>")
VALIDATORS = (*_COMPARISONS, "bounds<>", "open_bounds<>", "finite<>", "one_of<>", "not_empty<>",
              "unique<>", "lower_element_bounds<>")
#: The value of ``default_value`` when an entry has none.
NO_DEFAULT = object()


@dataclass(frozen=True)
class FieldSpec:
    """One declared parameter.

    ``validation`` maps a validator name (:data:`VALIDATORS`) to its
    arguments, checked in order; ``refused_as`` names the field in the error
    of ``one_of<>`` (``unknown gait 'x', ...``); ``default_value`` is the
    default of a parameter no YAML file holds (:data:`NO_DEFAULT`: none).
    """

    name: str
    type: str
    unit: str
    description: str
    validation: tuple[tuple[str, Any], ...] = ()
    refused_as: str = ""
    default_value: Any = NO_DEFAULT

    @property
    def choices(self) -> tuple[str, ...]:
        """The words of ``one_of<>`` (empty without one)."""
        for name, args in self.validation:
            if name == "one_of<>":
                return tuple(args[0])
        return ()

    @property
    def lower_bound(self) -> float | None:
        """The lowest value any validator lets through (None: unbounded below)."""
        bounds = [float(args[0]) for name, args in self.validation
                  if name in ("gt<>", "gt_eq<>", "bounds<>", "open_bounds<>")]
        return min(bounds) if bounds else None

    @property
    def integer_bounds(self) -> tuple[int, int] | None:
        """(low, high) of the ``bounds<>`` of an int (None: not an int, or no ``bounds<>``)."""
        for name, args in self.validation:
            if name == "bounds<>" and self.type == "int":
                return int(args[0]), int(args[1])
        return None

    def constraints(self) -> str:
        """The validators as text, e.g. ``> 0``, ``0..99``, ``one of paper, hybrid``."""
        parts = []
        for name, args in self.validation:
            if name in _COMPARISONS:
                parts.append(f"{_COMPARISONS[name][0].replace('at most', '<=')} {args[0]:g}")
            elif name == "bounds<>":
                parts.append(f"{args[0]:g}..{args[1]:g}" if self.type == "int"
                             else f"[{args[0]:g}, {args[1]:g}]")
            elif name == "open_bounds<>":
                parts.append(f"({args[0]:g}, {args[1]:g})")
            elif name == "finite<>":
                parts.append("finite")
            elif name == "not_empty<>":
                parts.append("not empty")
            elif name == "unique<>":
                parts.append("distinct")
            elif name == "lower_element_bounds<>":
                parts.append(f"each >= {args[0]:g}")
            else:
                parts.append("one of " + ", ".join(args[0]))
        return ", ".join(parts)

    def check(self, owner: str, value: Any) -> None:
        """Raise :class:`ConfigError` (one line) unless ``value`` passes every validator.

        ``owner`` is the dataclass the field belongs to (``TrajectoryGains``),
        or the section (``driver``): the errors read
        ``TrajectoryGains.lambda_per_s must be > 0, got 0.0``. An int must be
        an integer (``driver.baud must be a positive integer, got 0``).
        """
        where = f"{owner}.{self.name}"
        unit = "" if self.unit in ("", "1") else f" {self.unit}"
        for name, args in self.validation:
            if name == "one_of<>":
                words = ", ".join(args[0])
                if value not in args[0]:
                    raise ConfigError(
                        f"unknown {self.refused_as} {value!r}, expected one of {words}"
                        if self.refused_as else f"{where} must be one of {words}, got {value!r}")
                continue
            if name == "bounds<>" and self.type == "int":
                if not (isinstance(value, int) and not isinstance(value, bool)
                        and args[0] <= value <= args[1]):
                    raise ConfigError(f"{where} must be an integer in {args[0]}..{args[1]}, "
                                      f"got {value!r}")
                continue
            if name == "not_empty<>":
                if not (isinstance(value, str) and value != ""):
                    raise ConfigError(f"{where} must be a non-empty string, got {value!r}")
                continue
            if name in ("unique<>", "lower_element_bounds<>"):
                _check_elements(where, name, args, value)
                continue
            # A number first: math.isfinite('abc') would raise a TypeError without the field's name.
            number = isinstance(value, numbers.Real) and math.isfinite(value)
            if self.type == "int" and name in _COMPARISONS:
                integer = isinstance(value, int) and not isinstance(value, bool)
                symbol = _COMPARISONS[name][0].replace("at most", "<=")
                if not (integer and _COMPARISONS[name][1](value, args[0])):
                    text = ("a positive integer" if (name, args[0]) == ("gt<>", 0)
                            else f"{symbol} {args[0]:g}" if integer
                            else f"an integer {symbol} {args[0]:g}")
                    raise ConfigError(f"{where} must be {text}, got {value!r}")
            elif name in _COMPARISONS:
                text, passes = _COMPARISONS[name]
                suffix = unit if name == "lt_eq<>" else ""
                if not (number and passes(value, args[0])):
                    raise ConfigError(f"{where} must be {text} {args[0]:g}{suffix}, got {value!r}")
            elif name == "bounds<>":
                if not (number and args[0] <= value <= args[1]):
                    raise ConfigError(f"{where} must be in [{args[0]:g}, {args[1]:g}]{unit}, "
                                      f"got {value!r}")
            elif name == "open_bounds<>":
                if not (number and args[0] < value < args[1]):
                    raise ConfigError(f"{where} must be in ({args[0]:g}, {args[1]:g}){unit}, "
                                      f"got {value!r}")
            elif not number:  # finite<>
                raise ConfigError(f"{where} must be finite, got {value!r}")


def _check_elements(where: str, name: str, args: tuple, value: Any) -> None:
    """``unique<>`` and ``lower_element_bounds<>`` of an array value."""
    items = list(value) if isinstance(value, (list, tuple)) else None
    if name == "unique<>":
        if items is None or len(set(items)) != len(items):
            raise ConfigError(f"{where} must hold distinct values, got {value!r}")
    elif items is None or any(not isinstance(v, numbers.Real) or v < args[0] for v in items):
        raise ConfigError(f"{where} must hold values >= {args[0]:g}, got {value!r}")


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


def _field_spec(path: Path, dotted: str, entry: Any) -> FieldSpec:
    _require(isinstance(entry, Mapping), f"{path}: {dotted}: expected a mapping of type, "
                                         f"unit, description, validation")
    unknown = set(entry) - {"type", "unit", "description", "validation", "refused_as",
                            "default_value"}
    _require(not unknown, f"{path}: {dotted}: unknown key(s) {', '.join(sorted(unknown))}")
    _require(entry.get("type") in TYPES,
             f"{path}: {dotted}: type must be one of {', '.join(TYPES)}, got {entry.get('type')!r}")
    _require(isinstance(entry.get("description"), str) and entry["description"].strip() != "",
             f"{path}: {dotted}: no description")
    _require(entry["type"] not in ("double", "int", "int_array")
             or isinstance(entry.get("unit"), str),
             f"{path}: {dotted}: a number needs a unit (\"1\" if it has none)")
    validation = entry.get("validation") or {}
    _require(isinstance(validation, Mapping), f"{path}: {dotted}: validation must be a mapping")
    for name, args in validation.items():
        _require(name in VALIDATORS, f"{path}: {dotted}: unknown validator {name!r}, expected "
                                     f"one of {', '.join(VALIDATORS)}")
        expected = 2 if name in ("bounds<>", "open_bounds<>") else 0 if name in _NO_ARGUMENT else 1
        _require(len(args or ()) == expected,
                 f"{path}: {dotted}: {name} takes {expected} argument(s), got {args!r}")
    spec = FieldSpec(name=dotted.rsplit(".", 1)[1], type=entry["type"],
                     unit=str(entry.get("unit", "")), description=entry["description"].strip(),
                     validation=tuple((name, tuple(args or ())) for name, args in validation.items()),
                     refused_as=str(entry.get("refused_as", "")),
                     default_value=entry.get("default_value", NO_DEFAULT))
    if spec.default_value is not NO_DEFAULT:
        try:
            spec.check(dotted.rsplit(".", 1)[0], spec.default_value)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {dotted}: default_value refused: {exc}") from exc
    return spec


def _is_field(entry: Any) -> bool:
    return isinstance(entry, Mapping) and "type" in entry


def load_schema(config_dir: str | Path) -> dict[str, dict[str, FieldSpec]]:
    """Read ``config_dir/parameters.schema.yaml``.

    Parameters
    ----------
    config_dir : str or Path
        The configuration folder (``src/hipwalk_bringup/config`` or its
        installed copy).

    Returns
    -------
    dict
        Section path (``robot``, ``gaits.passive``, ``gaits.__each_gait``)
        -> field name -> :class:`FieldSpec`, in the file's order.

    Raises
    ------
    ConfigError
        One line: the file is missing, not YAML, or an entry is malformed.
    """
    path = Path(config_dir) / SCHEMA_FILE
    _require(path.is_file(), f"missing parameter schema {path}")
    document = read_yaml(path)
    _require(isinstance(document, Mapping), f"{path}: not a YAML mapping")
    sections: dict[str, dict[str, FieldSpec]] = {}

    def walk(prefix: str, body: Any) -> None:
        _require(isinstance(body, Mapping), f"{path}: {prefix}: expected a mapping of fields")
        _require(len(body) > 0, f"{path}: {prefix}: declares no parameter")
        for key, entry in body.items():
            dotted = f"{prefix}.{key}"
            if _is_field(entry):
                sections.setdefault(prefix, {})[key] = _field_spec(path, dotted, entry)
            else:
                walk(dotted, entry)

    for section, body in document.items():
        walk(str(section), body)
    return sections


def check_values(specs: Mapping[str, FieldSpec], values: Mapping[str, Any], owner: str) -> None:
    """Check every value of a section that has a spec (see :meth:`FieldSpec.check`)."""
    for name, spec in specs.items():
        if name in values:
            spec.check(owner, values[name])
