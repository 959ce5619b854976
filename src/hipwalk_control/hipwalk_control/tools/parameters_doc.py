"""Write docs/parameters.md, the parameter reference, from parameters.schema.yaml.

Usage::

    parameters_doc --config-dir src/hipwalk_bringup/config --output docs/parameters.md

(or ``python -m hipwalk_control.tools.parameters_doc ...``). The table lists
every configuration parameter (the driver's, calibrate's and the process
runtime's too) with its type, unit, constraints, shipped value and
description; src/hipwalk_control/test/test_params_doc.py fails
while the committed file differs from what this writes.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Mapping

from hipwalk_control.core import cli
from hipwalk_control.core.config import read_schema
from hipwalk_control.ros.config_location import config_dir
from hipwalk_control.core.param_schema import EACH_GAIT, EACH_LEG, NO_DEFAULT, SCHEMA_FILE, FieldSpec
from hipwalk_control.core.params import CONFIG_FILES, TUNE_SPACE_FILE, ConfigError, load_sections

#: The command that regenerates the committed reference (from the repository's top folder).
REGENERATE = ("python -m hipwalk_control.tools.parameters_doc "
              "--config-dir src/hipwalk_bringup/config --output docs/parameters.md")


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, Mapping):
        return ", ".join(f"{k}: {_value(v)}" for k, v in value.items())
    return f"{value!r}" if isinstance(value, str) else f"{value}"


def _shipped(sections: Mapping[str, Any], section: str, spec: FieldSpec) -> str:
    """The shipped value(s) of one entry (the named gaits: one per gait; the leg slots: one
    per slot; a parameter of no file: its ``default_value``)."""
    name = spec.name
    if spec.default_value is not NO_DEFAULT:
        return _value(spec.default_value)
    if section == f"gaits.{EACH_GAIT}":
        return _value({gait: body[name] for gait, body in sections["gaits"].items()
                       if gait != "passive" and isinstance(body, Mapping) and name in body})
    if f".{EACH_LEG}." in section:
        above, _, below = section.partition(f".{EACH_LEG}.")
        slots = _shipped_node(sections, above)
        return _value({slot: body[below][name] for slot, body in slots.items()
                       if isinstance(body, Mapping) and name in body.get(below, {})})
    node = _shipped_node(sections, section)
    return _value(node[name]) if name in node else ""


def _shipped_node(sections: Mapping[str, Any], section: str) -> Mapping[str, Any]:
    node: Any = sections
    for key in section.split("."):
        node = node.get(key, {}) if isinstance(node, Mapping) else {}
    return node if isinstance(node, Mapping) else {}


def _value_files(directory: Path) -> list[Path]:
    """The value files of the folder: params.CONFIG_FILES, then every other YAML file
    (driver.yaml, calibrate.yaml) but the schema and tune's search space."""
    others = sorted(p.name for p in directory.glob("*.yaml")
                    if p.name not in CONFIG_FILES and p.name not in (SCHEMA_FILE, TUNE_SPACE_FILE))
    return [directory / name for name in (*CONFIG_FILES, *others)]


def _files_of(paths: list[Path]) -> dict[str, str]:
    """Top-level section -> the value file that holds it."""
    where: dict[str, str] = {}
    for path in paths:
        for section in load_sections([path]):
            where.setdefault(section, path.name)
    return where


def _title(section: str, sections: Mapping[str, Any]) -> str:
    """The heading of a schema section (the placeholders as the names they stand for)."""
    if section == f"gaits.{EACH_GAIT}":
        return "gaits.&lt;stroll, average, brisk&gt;"
    if f".{EACH_LEG}." in section:
        above, _, below = section.partition(f".{EACH_LEG}.")
        return f"{above}.&lt;{', '.join(_shipped_node(sections, above))}&gt;.{below}"
    return section


def render(directory: str | Path) -> str:
    """The Markdown of docs/parameters.md for the configuration folder ``directory``.

    Raises
    ------
    ConfigError
        One line: the schema or a value file is invalid.
    """
    directory = Path(directory)
    schema = read_schema(directory)
    paths = _value_files(directory)
    sections = load_sections(paths)
    files = _files_of(paths)
    lines = [
        "# Parameters",
        "",
        "<!-- Generated from src/hipwalk_bringup/config/parameters.schema.yaml; do not edit.",
        f"     Regenerate: {REGENERATE} -->",
        "",
        "Every configuration parameter of hipwalk, declared in",
        "`src/hipwalk_bringup/config/parameters.schema.yaml` (type, unit, constraints,",
        "description) with its value from the YAML file named per section. Each is a ROS",
        "parameter `section.name` of the nodes that use its section (`-p section.name:=value`,",
        "`--params-file`); bringup checks `-p` values against the same schema before it starts",
        "anything. Unit `1`: dimensionless. Relations between fields are named in the",
        "descriptions and checked when the configuration is built. The `runtime` parameters",
        "have no file: their value here is the schema's default. The `nodes.NODE` parameters",
        "are that node's own: declared by it alone under their plain name",
        "(`sim_node --ros-args -p duration_s:=5`), their value here the schema's default.",
        "",
    ]
    for section, specs in schema.items():
        where = files.get(section.split(".")[0], "default in the schema")
        lines += [f"## `{_title(section, sections)}` ({where})", "",
                  "| parameter | type | unit | constraints | value | description |",
                  "| --- | --- | --- | --- | --- | --- |"]
        spec: FieldSpec
        for name, spec in specs.items():
            lines.append(f"| `{name}` | {spec.type} | {_cell(spec.unit or '')} | "
                         f"{_cell(spec.constraints())} | {_cell(_shipped(sections, section, spec))} | "
                         f"{_cell(spec.description)} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Write (or, with ``--check``, compare) the parameter reference."""
    parser = cli.ArgumentParser(prog="parameters_doc", description=__doc__.splitlines()[0])
    parser.add_argument("--config-dir", default=None,
                        help="configuration folder (default $HIPWALK_CONFIG_DIR, else the "
                             "installed share/hipwalk_bringup/config)")
    parser.add_argument("--output", default=None, help="file to write (default: standard output)")
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 if --output differs from what would be written")
    options = parser.parse_args(argv)
    try:
        text = render(config_dir(options.config_dir))
    except (ConfigError, OSError) as exc:
        print(f"parameters_doc: {exc}", file=sys.stderr)
        return 2
    if options.output is None:
        sys.stdout.write(text)
        return 0
    output = Path(options.output)
    if options.check:
        current = output.read_text(encoding="utf-8") if output.is_file() else None
        if current != text:
            print(f"parameters_doc: {output} is stale; regenerate it: {REGENERATE}", file=sys.stderr)
            return 1
        return 0
    try:
        output.write_text(text, encoding="utf-8")
    except OSError as exc:
        print(f"parameters_doc: cannot write {output} ({exc.strerror or exc})", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
