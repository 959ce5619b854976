"""Bad input to bringup and report: one line on stderr, exit code 2, no traceback.

Each case runs the installed executable. bringup checks the configuration every node
will build (parameter files, -p values read as rcl reads them) before it starts any;
report reads what a cut bag holds and says what was cut.
"""
from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from hipwalk_control.core.params import ConfigError
from hipwalk_control.core.rcl_values import ros_parameter_value

from graph import python_program, wait_until
from hipwalk_control.ros.install_paths import executable

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "hipwalk_bringup" / "test"))
import cdr_samples  # noqa: E402  (the bringup package's test helpers)


def _refused(tool: str, *args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run an installed tool of hipwalk_bringup; assert exit 2, one line on stderr, no traceback."""
    result = subprocess.run([str(executable("hipwalk_bringup", tool)), *args], cwd=cwd,
                            capture_output=True, text=True, timeout=120)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert len(lines) == 1 and lines[0].startswith(f"{tool}: "), result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    return result


def test_a_params_file_that_is_not_utf8_is_refused(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(b"/**:\n  ros__parameters:\n    trajectory:\n      # \xe9ta\n")
    result = _refused("bringup", "--duration", "1", "--params-file", str(path))
    assert "not UTF-8" in result.stderr and str(path) in result.stderr


def test_a_params_file_that_is_not_yaml_is_refused(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("/**:\n  ros__parameters:\n    trajectory: {lambda_per_s: [30\n")
    result = _refused("bringup", "--duration", "1", "--params-file", str(path))
    assert "not valid YAML at line" in result.stderr and str(path) in result.stderr


def test_a_bad_parameter_value_is_refused_before_any_node_starts():
    result = _refused("bringup", "--duration", "1", "-p", "trajectory.lambda_per_s:=abc")
    assert "lambda_per_s must be > 0, got 'abc'" in result.stderr
    assert "leg(s)" not in result.stdout  # refused before the run began


def test_a_negative_settle_is_refused():
    result = _refused("bringup", "--duration", "1", "--settle", "-3")
    assert "--settle must be >= 0" in result.stderr


def test_children_stopped_in_the_middle_of_their_imports_end_quietly(processes):
    """Ctrl-C while the nodes still import (seconds of numba and rclpy): no traceback.

    bringup stops its children with SIGTERM: a child without its handler yet
    ends at once and quietly (SIGINT would raise KeyboardInterrupt in an import).
    """
    bringup = processes.start("hipwalk_bringup", "bringup", "--duration", "5")
    wait_until(lambda: "controllers_node" in map(python_program, processes.tree(bringup)),
               120.0, what="controllers_node started")
    os.killpg(bringup.pid, signal.SIGINT)
    assert bringup.wait(timeout=60) == 0, processes.output("bringup")
    output = processes.output("bringup")
    assert "Traceback" not in output and "KeyboardInterrupt" not in output, output
    wait_until(lambda: not processes.tree(bringup), 5.0, what="no process left behind")


def _cut_bag(tmp_path: Path, keep_metadata: bool) -> Path:
    """A bag of 6000 torque and force samples whose .mcap is cut in the middle of a chunk."""
    from hipwalk_bringup.ros import bag_topics, bag_writer

    whole = tmp_path / "whole"
    writer = bag_writer.BagWriter(whole)
    torque = writer.add_topic(bag_topics.TopicSpec("/hip/torque", "hipwalk_msgs/msg/HipTorque",
                                               True, 1000, ""))
    force = writer.add_topic(bag_topics.TopicSpec("/hip/force", "hipwalk_msgs/msg/ForceState",
                                              True, 1000, ""))
    writer.start()
    for k in range(6000):
        stamp = k * 1_000_000
        writer.put(torque, stamp, cdr_samples.hip_torque(
            stamp, k, torque=0.1, theta1d=0.0, theta1=0.0, error=0.0, dtheta1=0.0, theta2=0.0,
            s=0.0, phi=0.5, gain=1.0))
        writer.put(force, stamp, cdr_samples.force_state(stamp, k, desired=1.0, measured=1.0,
                                                         s=0.0, phi=1.0))
    writer.close()
    cut = tmp_path / ("cut_with_metadata" if keep_metadata else "cut")
    shutil.copytree(whole, cut)
    if not keep_metadata:
        (cut / "metadata.yaml").unlink()
    mcap = cut / "whole.mcap"
    mcap.write_bytes(mcap.read_bytes()[: int(mcap.stat().st_size * 0.7)])
    return cut


@pytest.mark.parametrize("keep_metadata", [True, False])
def test_report_of_a_cut_bag_reads_what_is_readable_and_says_what_was_cut(tmp_path,
                                                                          keep_metadata):
    cut = _cut_bag(tmp_path, keep_metadata)
    out = tmp_path / "report"
    result = _refused("report", str(cut), "--no-figures", "--out", str(out))
    assert "the .mcap is cut short: read" in result.stderr, result.stderr
    assert (" of 12000 messages" in result.stderr) == keep_metadata, result.stderr
    assert (out / "metrics.md").is_file()  # the report of what was readable
    assert "samples (torque and force paired)" in result.stdout


#: -p values and what rcl makes of them (checked against rcl itself below).
_VALUES = ["abc", "30", "30.0", "1e3", "-0.5", "010", "0x1F", "08", "1_000", "nan", "inf",
           "-Infinity", ".inf", "-.Inf", ".NaN", "yes", "y", "Off", "true", "null", "~",
           "'30'", '"1e3"', "1e400", "1e-310", "99999999999999999999", "9223372036854775807",
           "0x1.8p1", "0x.8", "0x1p-1074", "0x1p2000", "4.9e-324", "INFINITY", "nan(12)",
           "3 # comment", "[1, 2]", "[1.5, 2.5]", "[a, 'b']", "[yes, no]", "- 7"]
_REFUSED = ["", " ", "[]", "[1.0, 2]", "['a', 1]", "{a: 1}", "a: b", "'abc", "-"]


def test_parameter_values_are_read_as_rcl_reads_them(ros_domain):
    """bringup's check reads a -p value as the nodes get it: the same type, the same value."""
    import rclpy
    from rclpy.node import Node

    context = rclpy.Context()
    args = ["--ros-args"]
    for i, text in enumerate(_VALUES):
        args += ["-p", f"p{i}:={text}"]
    rclpy.init(args=args, context=context, domain_id=ros_domain)
    try:
        node = Node("rcl_values", context=context, start_parameter_services=False,
                    automatically_declare_parameters_from_overrides=True)
        for i, text in enumerate(_VALUES):
            theirs = node.get_parameter(f"p{i}").value
            ours = ros_parameter_value(text)
            if isinstance(theirs, float) and math.isnan(theirs):
                assert isinstance(ours, float) and math.isnan(ours), text
                continue
            assert type(ours) is type(theirs) and ours == theirs, (text, ours, theirs)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    for text in _REFUSED:
        with pytest.raises(ConfigError):
            ros_parameter_value(text)
        context = rclpy.Context()
        try:  # rcl refuses it too: at init, or no value for the node's parameter
            rclpy.init(args=["--ros-args", "-p", f"p:={text}"], context=context,
                       domain_id=ros_domain)
        except Exception:  # noqa: BLE001 - rclpy's RCLError
            continue
        try:
            with pytest.raises(ValueError):
                Node("rcl_refused", context=context, start_parameter_services=False,
                     automatically_declare_parameters_from_overrides=True)
        finally:
            rclpy.shutdown(context=context)
