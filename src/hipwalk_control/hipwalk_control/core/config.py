"""Load the configuration folder into a :class:`~hipwalk_control.core.params.Config`.

The folder (``src/hipwalk_bringup/config`` or its installed copy) is always
passed in: this module never looks for it. The ROS nodes and the tools
resolve it in one place,
:func:`hipwalk_control.ros.config_location.config_dir`.

Every value is checked against ``parameters.schema.yaml`` in the same folder
(:mod:`hipwalk_control.core.param_schema`), and the schema against the
dataclasses of :mod:`hipwalk_control.core.params`: a field without a schema
entry, or an entry without a field, is an error. The sections of
:data:`OWNED_ELSEWHERE` (the driver's, the rig calibration's and check's,
the process runtime's, each node's own) are checked by the modules that own
them: against their dataclasses with :func:`check_section`, or, for a node's
own parameters, against the names the node reads. This module sits above
both the dataclasses and the passive gait solver
(:mod:`hipwalk_control.core.passive_gait`), which it hands to the gait table.

Nothing in this module imports ROS.
"""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any, Mapping

from hipwalk_control.core.param_schema import EACH_GAIT, FieldSpec, check_values, load_schema
from hipwalk_control.core.params import (CONFIG_FILES, CONTROLLERS, DRIVER_FILE,
                                         FOREIGN_VALVE_COMMANDS, GAIT_NAMES, LEG_MODELS,
                                         MAX_RAMP_S, SECTIONS, Config, ConfigError, Gait,
                                         GaitTable, PassiveGaitParams, apply_override,
                                         build_section, load_sections)
from hipwalk_control.core.passive_gait import passive_gait

Schema = Mapping[str, Mapping[str, FieldSpec]]

#: Schema section -> the dataclass whose fields it declares.
SCHEMA_CLASSES: dict[str, type] = {**SECTIONS, "gait": GaitTable,
                                   f"gaits.{EACH_GAIT}": Gait, "gaits.passive": PassiveGaitParams}
#: Fields that are no parameter: the gait's name is its key in the table;
#: the table's gaits, passive parameters and robot are built from other sections.
_NOT_PARAMETERS = {"gait": {"named", "passive", "robot"}, f"gaits.{EACH_GAIT}": {"name"}}
_TYPES = {"float": "double", "int": "int", "bool": "bool", "str": "string",
          "tuple[int, ...]": "int_array"}
#: Top-level schema sections whose dataclasses live outside this package -> the module
#: that checks them against its fields (with :func:`check_section`).
OWNED_ELSEWHERE = {"driver": "hipwalk_driver/core/calibration.py",
                   "calibrate": "hipwalk_driver/core/rig_calibration.py",
                   "rig_check": "hipwalk_driver/core/rig_check.py",
                   "runtime": "hipwalk_control/ros/runtime.py",
                   "nodes": "hipwalk_control/ros/node_parameters.py"}
#: Choices the code implements (kernel ids, argparse choices): the schema must list the same.
_CHOICES = {"trajectory.leg_model": LEG_MODELS, "trajectory.controller": CONTROLLERS,
            "control.foreign_valve_commands": FOREIGN_VALVE_COMMANDS, "gait.name": GAIT_NAMES}


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


def parameter_fields(cls: type, section: str) -> dict[str, str]:
    """Field name -> schema type of the parameters of ``cls`` (schema section ``section``)."""
    skip = _NOT_PARAMETERS.get(section, set())
    return {f.name: _TYPES.get(str(f.type), str(f.type)) for f in fields(cls)
            if f.init and f.name not in skip and not f.metadata.get("derived")}


def check_section(schema: Schema, section: str, cls: type,
                  not_parameters: frozenset[str] | set[str] = frozenset()) -> None:
    """Refuse a schema section that does not declare exactly the fields of ``cls``.

    Parameters
    ----------
    schema : Mapping
        :func:`load_schema` of the configuration folder.
    section : str
        The schema section (``driver``, ``driver.calibration.__each_leg.valve``).
    cls : type
        The dataclass it declares.
    not_parameters : set of str
        Fields of ``cls`` that are no parameter (built from other sections).

    Raises
    ------
    ConfigError
        One line: a field without an entry, an entry without a field, or a
        type that differs from the dataclass's.
    """
    declared = schema.get(section, {})
    wanted = {name: kind for name, kind in parameter_fields(cls, section).items()
              if name not in not_parameters}
    extra = sorted(set(declared) - set(wanted))
    _require(not extra, f"parameters.schema.yaml: {section}: no field "
                        f"{cls.__name__}.{extra[0] if extra else ''} for the entry")
    missing = sorted(set(wanted) - set(declared))
    _require(not missing, f"parameters.schema.yaml: {section}: no entry for the field "
                          f"{cls.__name__}.{missing[0] if missing else ''}")
    for name, spec in declared.items():
        _require(spec.type == wanted[name],
                 f"parameters.schema.yaml: {section}.{name}: type {spec.type}, but "
                 f"{cls.__name__}.{name} is {wanted[name]}")


def check_schema(schema: Schema) -> None:
    """Refuse a schema that does not declare exactly the dataclasses' fields.

    The sections of :data:`OWNED_ELSEWHERE` are left to their owners.

    Raises
    ------
    ConfigError
        One line: a section or field without its counterpart, a type that
        differs from the dataclass's, or choices other than the code's.
    """
    unknown = {s for s in set(schema) - set(SCHEMA_CLASSES)
               if s.split(".", 1)[0] not in OWNED_ELSEWHERE}
    _require(not unknown, f"parameters.schema.yaml: section(s) {', '.join(sorted(unknown))} "
                          f"describe no configuration")
    for section, cls in SCHEMA_CLASSES.items():
        check_section(schema, section, cls)
    for dotted, choices in _CHOICES.items():
        section, name = dotted.rsplit(".", 1)
        _require(schema[section][name].choices == choices,
                 f"parameters.schema.yaml: {dotted}: one_of<> must list {', '.join(choices)}")
    _require(dict(schema["gait"]["ramp_s"].validation).get("lt_eq<>") == (MAX_RAMP_S,),
             f"parameters.schema.yaml: gait.ramp_s: lt_eq<> must be [{MAX_RAMP_S:g}]")


def read_schema(config_dir: str | Path) -> Schema:
    """The checked schema of ``config_dir`` (:func:`load_schema`, then :func:`check_schema`)."""
    schema = load_schema(config_dir)
    check_schema(schema)
    return schema


def _checker(schema: Schema, section: str, owner: str):
    specs = schema[section]
    return lambda values: check_values(specs, values, owner)


def config_from_sections(sections: Mapping[str, Any], schema: Schema) -> Config:
    """Build a :class:`Config` from a dict of sections (as in the YAML files).

    Parameters
    ----------
    sections : Mapping
        Section name -> its keys, as :func:`hipwalk_control.core.params.load_sections` merges them.
    schema : Mapping
        :func:`read_schema` of the configuration folder: every value is checked against it.

    Raises
    ------
    ConfigError
        One line: a missing section or key, an unknown key, a value the
        schema refuses, or fields that contradict each other.
    """
    built = {}
    for name, cls in SECTIONS.items():
        _require(name in sections, f"missing configuration section {name!r}")
        built[name] = build_section(cls, sections[name], name,
                                    _checker(schema, name, cls.__name__))
    _require("gait" in sections and "gaits" in sections, "missing section 'gait' or 'gaits'")
    for name in ("gait", "gaits"):
        _require(isinstance(sections[name], Mapping),
                 f"section {name!r}: expected a mapping of keys, got {sections[name]!r}")
    each = _checker(schema, f"gaits.{EACH_GAIT}", "Gait")
    named = {}
    for gait_name, body in sections["gaits"].items():
        if gait_name == "passive":
            continue
        _require(isinstance(body, Mapping),
                 f"section 'gaits.{gait_name}': expected a mapping of keys, got {body!r}")
        named[gait_name] = build_section(Gait, {"name": gait_name, **body}, f"gaits.{gait_name}",
                                         each)
    passive = None
    if "passive" in sections["gaits"]:
        passive = build_section(PassiveGaitParams, sections["gaits"]["passive"], "gaits.passive",
                                _checker(schema, "gaits.passive", "PassiveGaitParams"))
    gait = sections["gait"]
    # The table's other fields come from other sections: only the gait keys are checked here.
    gait_keys = set(parameter_fields(GaitTable, "gait"))
    unknown = set(gait) - gait_keys
    _require(not unknown, f"section 'gait': unknown key(s) {', '.join(sorted(unknown))}")
    missing = {"name", "custom_amplitude_rad", "custom_omega_radps"} - set(gait)  # ramp_s: 0 s
    _require(not missing, f"section 'gait': missing key(s) {', '.join(sorted(missing))}")
    check_values(schema["gait"], gait, "GaitTable")
    built["gaits"] = GaitTable(named=named, passive=passive, robot=built["robot"],
                               passive_solver=passive_gait, **{
        k: (float(v) if isinstance(v, int) else v) for k, v in gait.items()
    })
    if built["gaits"].name == "passive":
        built["gaits"].get()  # computes (or loads) the limit cycle; ConfigError if there is none
    return Config(**built)


def load_config(config_dir: str | Path, overrides: Mapping[str, Any] | None = None,
                extra_files: list[str | Path] | None = None) -> Config:
    """Load every YAML file of the configuration folder into a :class:`Config`.

    Parameters
    ----------
    config_dir : str or Path
        Folder holding robot.yaml, actuator.yaml, gains.yaml, gaits.yaml,
        sim.yaml and parameters.schema.yaml (the caller resolves it:
        :func:`hipwalk_control.ros.config_location.config_dir`).
    overrides : Mapping, optional
        Dotted keys to replace, e.g. ``{"gait.name": "brisk"}``.
    extra_files : list, optional
        Further parameter files merged on top, in order.

    Raises
    ------
    ConfigError
        One line: a missing file or any reason of :func:`config_from_sections`.
    """
    directory = Path(config_dir)
    schema = read_schema(directory)
    paths = [directory / name for name in CONFIG_FILES]
    for path in paths:
        _require(path.is_file(), f"missing configuration file {path}")
    paths += [Path(p) for p in (extra_files or [])]
    sections = load_sections(paths)
    for dotted, value in (overrides or {}).items():
        apply_override(sections, dotted, value)
    return config_from_sections(sections, schema)


def driver_section(config_dir: str | Path) -> dict[str, Any]:
    """The ``driver`` section of ``config_dir``/driver.yaml (e.g. ``watchdog_ms``), unvalidated."""
    return load_sections([Path(config_dir) / DRIVER_FILE])["driver"]

