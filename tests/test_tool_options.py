"""Every command-line tool refuses an option it does not know in one line, exit code 2.

One parser for them all (:class:`hipwalk_control.core.cli.ArgumentParser`): the
reason and a pointer to ``--help``, never argparse's usage block or a traceback.
"""
from __future__ import annotations

import subprocess

import pytest

from hipwalk_control.ros.install_paths import executable

TOOLS = [
    ("hipwalk_bringup", "bringup"), ("hipwalk_bringup", "echo"), ("hipwalk_bringup", "record"),
    ("hipwalk_bringup", "report"), ("hipwalk_bringup", "experiments"),
    ("hipwalk_control", "controllers_node"), ("hipwalk_control", "parameters_doc"),
    ("hipwalk_control", "passive_gait"),
    ("hipwalk_driver", "arduino_emulator"), ("hipwalk_driver", "arduino_simavr"),
    ("hipwalk_driver", "flash"), ("hipwalk_driver", "calibrate"), ("hipwalk_driver", "rig_check"),
    ("hipwalk_sim", "offline_sim"),
]


@pytest.mark.parametrize("package, tool", TOOLS, ids=[tool for _, tool in TOOLS])
def test_an_unknown_option_is_refused_in_one_line(package, tool):
    result = subprocess.run([str(executable(package, tool)), "--no-such-option"],
                            capture_output=True, text=True, timeout=300)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    # The reason: the unknown option, or first a required argument that is missing.
    assert len(lines) == 1 and lines[0].startswith(f"{tool}: ") \
        and lines[0].endswith(f" (see {tool} --help)"), result.stderr
    assert "--no-such-option" in lines[0] or "required" in lines[0], result.stderr
