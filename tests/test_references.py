"""Every reference the repository makes to itself points at something that exists.

Docstrings, comments and docs name files (``docs/SAFETY.md``,
``src/hipwalk_sim/hipwalk_sim/core/plant.py``) and Python objects
(``hipwalk_control.core.cascade.trajectory_step``): after a module moves or a
function is renamed, a stale name is found here, not by a reader. The history
in CHANGELOG.md may name what no longer exists.
"""
from __future__ import annotations

import ast
import re
import subprocess
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TEXT_SUFFIXES = {".py", ".md", ".h", ".c", ".cpp", ".ino", ".yaml", ".xml", ".sh", ".txt", ".cfg",
                 ".ini", ".toml"}
PACKAGES = ("hipwalk_control", "hipwalk_sim", "hipwalk_driver", "hipwalk_bringup")
PATH_RE = re.compile(r"(?<![\w/.<])((?:docs|src|tests|bench|scripts|firmware)/[\w./-]*\w"
                     r"\.(?:py|md|yaml|xml|h|c|cpp|ino|txt|sh))\b")
DOTTED_RE = re.compile(r"(?<![\w.])((?:%s)(?:\.\w+)+)" % "|".join(PACKAGES))


def _files() -> list[Path]:
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                            check=True).stdout.split()
    return [ROOT / name for name in listed
            if (Path(name).suffix in TEXT_SUFFIXES or Path(name).name == "Makefile")
            and name != "CHANGELOG.md" and (ROOT / name).is_file()]


FILES = _files()


@cache
def _module_file(dotted: str) -> Path | None:
    parts = dotted.split(".")
    base = ROOT / "src" / parts[0] / Path(*parts)
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    return None


@cache
def _top_level_names(path: Path) -> frozenset[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                names.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((alias.asname or alias.name).split(".")[0] for alias in node.names)
        elif isinstance(node, (ast.If, ast.Try)):
            for sub in ast.walk(node):
                if isinstance(sub, (ast.FunctionDef, ast.ClassDef)):
                    names.add(sub.name)
                elif isinstance(sub, (ast.Import, ast.ImportFrom)):
                    names.update((a.asname or a.name).split(".")[0] for a in sub.names)
                elif isinstance(sub, ast.Assign):
                    names.update(n.id for t in sub.targets for n in ast.walk(t)
                                 if isinstance(n, ast.Name))
    return frozenset(names)


def _stale_dotted(dotted: str) -> str | None:
    """Why ``dotted`` names nothing, or None if it names a module or one of its objects."""
    dotted = dotted.rstrip(".")
    parts = dotted.split(".")
    for end in range(len(parts), 0, -1):
        module = _module_file(".".join(parts[:end]))
        if module is None:
            continue
        if end == len(parts) or parts[end].startswith("__"):
            return None
        if module.name == "__init__.py" and end == 1:
            return f"no module {'.'.join(parts[:2])}"
        if parts[end] in _top_level_names(module):
            return None
        return f"{'.'.join(parts[:end])} defines no {parts[end]}"
    return "no such module"


def _references(path: Path):
    text = path.read_text(errors="replace")
    for number, line in enumerate(text.splitlines(), 1):
        for match in PATH_RE.finditer(line):
            yield number, "file", match.group(1)
        for match in DOTTED_RE.finditer(line):
            yield number, "object", match.group(1)


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_reference_exists(path):
    stale = []
    for number, kind, ref in _references(path):
        if kind == "file":
            target = ROOT / ref
            if not (target.exists() or (path.parent / ref).exists()):
                stale.append(f"line {number}: {ref} (no such file)")
        else:
            why = _stale_dotted(ref)
            if why:
                stale.append(f"line {number}: {ref} ({why})")
    assert stale == []


def test_the_check_finds_a_stale_reference(tmp_path):
    package = "hipwalk_control"  # spelt apart, or this file would hold the stale names
    assert _stale_dotted(package + ".core.cascade.trajectory_step") is None
    assert _stale_dotted(package + ".core.cascade.no_such_function")
    assert _stale_dotted(package + ".node_util")
    sample = tmp_path / "sample.md"
    missing = "docs/" + "NO_SUCH.md"
    sample.write_text(f"see {missing} and {package}.core.params\n")
    assert list(_references(sample)) == [(1, "file", missing),
                                         (1, "object", package + ".core.params")]
