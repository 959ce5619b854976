"""The setup step: clear one-line reasons for missing prerequisites, and idempotence."""
from __future__ import annotations

import os
import stat
import subprocess
from pathlib import Path

import pytest

from graph import ROOT

SETUP = ROOT / "scripts" / "setup.sh"


def run_setup(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SETUP), *args], capture_output=True, text=True,
                          timeout=120, env={**os.environ, **(env or {})})


def path_without(tmp_path: Path, *missing: str) -> str:
    """A PATH holding every tool of this one except ``missing``."""
    folder = tmp_path / "bin"
    folder.mkdir()
    for directory in os.environ["PATH"].split(os.pathsep):
        if not os.path.isdir(directory):
            continue
        for entry in os.scandir(directory):
            target = folder / entry.name
            if entry.name in missing or target.exists():
                continue
            if entry.is_file() and os.access(entry.path, os.X_OK):
                target.symlink_to(entry.path)
    return str(folder)


def one_line_failure(result: subprocess.CompletedProcess) -> str:
    assert result.returncode != 0, result.stdout
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("setup: ")
    return lines[0]


def test_prerequisites_pass_here():
    result = run_setup("--check")
    assert result.returncode == 0, result.stderr
    assert "prerequisites OK" in result.stdout


def test_too_old_python_is_named(tmp_path):
    fake = tmp_path / "python3.9"
    fake.write_text("#!/bin/sh\necho 3.9\n")
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    line = one_line_failure(run_setup("--check", env={"PYTHON": str(fake)}))
    assert "Python 3.9 is not supported" in line


def test_missing_cmake_is_named(tmp_path):
    line = one_line_failure(run_setup("--check", env={"PATH": path_without(tmp_path, "cmake")}))
    assert "cmake is missing" in line


def test_missing_compiler_is_named(tmp_path):
    compilers = ("c++", "g++", "cc", "gcc") + tuple(
        name for name in os.listdir("/usr/bin") if name.startswith(("g++-", "gcc-", "x86_64-linux-gnu-g")))
    line = one_line_failure(run_setup("--check", env={"PATH": path_without(tmp_path, *compilers)}))
    assert "C++ compiler" in line or "C compiler" in line


def test_missing_debian_packages_without_apt_are_named(tmp_path):
    wanted = tmp_path / "debian.txt"
    wanted.write_text("# a package no machine has\nhipwalk-no-such-package=1.0\n")
    line = one_line_failure(run_setup("--check", env={
        "HIPWALK_DEBIAN_REQ": str(wanted), "PATH": path_without(tmp_path, "apt-get")}))
    assert "hipwalk-no-such-package=1.0" in line and "apt-get is not available" in line


def test_the_pinned_debian_packages_are_installed():
    """setup installed requirements/debian.txt (the AVR toolchain and simavr) at its versions."""
    wanted = [line.split("=", 1) for line in (ROOT / "requirements" / "debian.txt").read_text().splitlines()
              if line.strip() and not line.startswith("#")]
    assert {name for name, _ in wanted} >= {"gcc-avr", "avr-libc", "arduino-core-avr", "arduino-mk",
                                            "simavr", "libsimavr-dev", "libsimavrparts1"}
    for name, version in wanted:
        out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", name], capture_output=True,
                             text=True, timeout=30)
        assert out.returncode == 0, f"{name} is not installed"
        print(f"{name} {out.stdout} (pinned {version})")
        assert out.stdout == version, f"{name} {out.stdout} installed, {version} pinned"


def test_unreachable_registry_shows_the_underlying_error():
    # Port 9 (discard) on loopback: nothing listens, the connection is refused.
    line = one_line_failure(run_setup("--check", env={"PIP_INDEX_URL": "http://127.0.0.1:9/simple"}))
    assert "cannot reach the Python package registry" in line
    assert "Connection refused" in line


def test_second_setup_run_does_no_work():
    """After make test's own setup, nothing changed: no install, no colcon build."""
    result = run_setup()
    assert result.returncode == 0, result.stderr
    assert "installing" not in result.stdout and "colcon build" not in result.stdout, result.stdout


@pytest.mark.parametrize("package", ["hipwalk_msgs", "hipwalk_control", "hipwalk_driver",
                                     "hipwalk_sim", "hipwalk_bringup"])
def test_every_manifest_is_valid_format_3_with_its_dependencies(package):
    # colcon builds a package whose package.xml does not parse (it falls back to
    # setup.py), silently losing its dependencies: the install order and the
    # ament index then break at run time. Parse it as colcon and rosdep do.
    from catkin_pkg.package import parse_package

    manifest = parse_package(ROOT / "src" / package)
    assert manifest.name == package and manifest.package_format == 3
    manifest.validate()
    depends = {d.name for d in manifest.exec_depends + manifest.build_depends
               + manifest.buildtool_depends}
    expected = {"hipwalk_msgs": {"rosidl_default_generators"},
                "hipwalk_control": {"rclpy", "hipwalk_msgs"},
                "hipwalk_driver": {"hipwalk_control", "python3-serial"},
                "hipwalk_sim": {"hipwalk_control"},
                "hipwalk_bringup": {"hipwalk_control", "hipwalk_sim", "hipwalk_driver"}}[package]
    assert expected <= depends, depends
