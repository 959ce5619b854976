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
TYPES = ("double", "int", "bool", "string")
#: Schema key standing for every named gait of the ``gaits`` table.
EACH_GAIT = "__each_gait"
#: Validators whose argument is one bound (value <op> bound).
_COMPARISONS = {
    "gt<>": (">", lambda v, b: v > b),
    "gt_eq<>": (">=", lambda v, b: v >= b),
    "lt<>": ("<", lambda v, b: v < b),
    "lt_eq<>": ("at most", lambda v, b: v <= b),
}
VALIDATORS = (*_COMPARISONS, "bounds<>", "open_bounds<>", "finite<>", "one_of<>")


@dataclass(frozen=True)
class FieldSpec:
    """One declared parameter.

    ``validation`` maps a validator name (:data:`VALIDATORS`) to its
    arguments, checked in order; ``refused_as`` names the field in the error
    of ``one_of<>`` (``unknown gait 'x', ...``).
    """

    name: str
    type: str
    unit: str
    description: str
    validation: tuple[tuple[str, Any], ...] = ()
    refused_as: str = ""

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
            else:
                parts.append("one of " + ", ".join(args[0]))
        return ", ".join(parts)

    def check(self, owner: str, value: Any) -> None:
        """Raise :class:`ConfigError` (one line) unless ``value`` passes every validator.

        ``owner`` is the dataclass the field belongs to (``TrajectoryGains``):
        the errors read ``TrajectoryGains.lambda_per_s must be > 0, got 0.0``.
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
            # A number first: math.isfinite('abc') would raise a TypeError without the field's name.
            number = isinstance(value, numbers.Real) and math.isfinite(value)
            if name in _COMPARISONS:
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


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


def _field_spec(path: Path, dotted: str, entry: Any) -> FieldSpec:
    _require(isinstance(entry, Mapping), f"{path}: {dotted}: expected a mapping of type, "
                                         f"unit, description, validation")
    unknown = set(entry) - {"type", "unit", "description", "validation", "refused_as"}
    _require(not unknown, f"{path}: {dotted}: unknown key(s) {', '.join(sorted(unknown))}")
    _require(entry.get("type") in TYPES,
             f"{path}: {dotted}: type must be one of {', '.join(TYPES)}, got {entry.get('type')!r}")
    _require(isinstance(entry.get("description"), str) and entry["description"].strip() != "",
             f"{path}: {dotted}: no description")
    _require(entry["type"] not in ("double", "int") or isinstance(entry.get("unit"), str),
             f"{path}: {dotted}: a number needs a unit (\"1\" if it has none)")
    validation = entry.get("validation") or {}
    _require(isinstance(validation, Mapping), f"{path}: {dotted}: validation must be a mapping")
    for name, args in validation.items():
        _require(name in VALIDATORS, f"{path}: {dotted}: unknown validator {name!r}, expected "
                                     f"one of {', '.join(VALIDATORS)}")
        expected = 2 if name in ("bounds<>", "open_bounds<>") else 0 if name == "finite<>" else 1
        _require(len(args or ()) == expected,
                 f"{path}: {dotted}: {name} takes {expected} argument(s), got {args!r}")
    return FieldSpec(name=dotted.rsplit(".", 1)[1], type=entry["type"],
                     unit=str(entry.get("unit", "")), description=entry["description"].strip(),
                     validation=tuple((name, tuple(args or ())) for name, args in validation.items()),
                     refused_as=str(entry.get("refused_as", "")))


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
