"""controllers_node's own options: one leg, or every leg in one process (--legs, --mirrored)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from hipwalk_control.ros.controllers_node import check_legs, parse_args


def test_without_legs_it_is_one_leg_in_the_command_lines_namespace():
    options = parse_args([])
    assert options.legs is None and options.mirrored == []


def test_legs_and_mirrored_legs_are_read():
    options = parse_args(["--legs", "left", "right", "--mirrored", "right"])
    assert options.legs == ["left", "right"] and options.mirrored == ["right"]


@pytest.mark.parametrize("legs, mirrored, word", [
    (["left", "left"], [], "twice"),
    (["left", "1x"], [], "not a namespace name"),
    (["left", "a/b"], [], "not a namespace name"),
    (["left"], ["right"], "not in --legs"),
    (None, ["right"], "needs --legs"),
])
def test_a_leg_list_that_cannot_name_namespaces_is_refused(legs, mirrored, word):
    with pytest.raises(ValueError, match=word):
        check_legs(legs, mirrored)


def _run(script: str, ros_args: list[str]) -> dict:
    # A process of its own: the nodes need an rclpy context, and the command
    # line's ROS arguments are global to the process.
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": "91"}
    program = textwrap.dedent("""
        import json, sys
        import rclpy
        from hipwalk_control.ros import controllers_node
        rclpy.init(args=["controllers_node", "--ros-args", *sys.argv[1:]])
    """) + textwrap.dedent(script)
    out = subprocess.run([sys.executable, "-c", program, *ros_args], capture_output=True,
                         text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_every_leg_gets_both_nodes_in_its_namespace_and_mirrored_decides_the_gait():
    result = _run("""
        nodes = controllers_node.every_leg_nodes(["left", "right"], ["right"])
        names = sorted(node.get_fully_qualified_name() for node in nodes)
        mirror = {node.get_namespace(): node.get_parameter("mirror_gait").value
                  for node in nodes if node.has_parameter("mirror_gait")}
        topics = sorted(name for node in nodes for name, _ in node.get_publisher_names_and_types_by_node(
            node.get_name(), node.get_namespace()) if "hip/" in name)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        print(json.dumps({"names": names, "mirror": mirror, "topics": topics}))
    """, ["-p", "mirror_gait:=true"])  # --mirrored, not the command line, decides per leg
    assert result["names"] == ["/left/force_controller", "/left/trajectory_controller",
                               "/right/force_controller", "/right/trajectory_controller"]
    assert result["mirror"] == {"/left": False, "/right": True}
    assert {"/left/hip/torque", "/left/hip/valve_command", "/left/hip/force",
            "/right/hip/torque", "/right/hip/valve_command",
            "/right/hip/force"} <= set(result["topics"])


def test_a_namespace_remap_with_legs_is_refused_and_leaves_no_node():
    result = _run("""
        try:
            controllers_node.every_leg_nodes(["left", "right"], [])
            said = ""
        except ValueError as exc:
            said = str(exc)
        # The process's own nodes are in its graph at once (one participant per context).
        probe = rclpy.create_node("probe")
        left = [n for n in probe.get_node_names_and_namespaces() if n[0] != "probe"]
        probe.destroy_node()
        rclpy.try_shutdown()
        print(json.dumps({"said": said, "left": left}))
    """, ["-r", "__ns:=/robot"])
    assert "drop -r __ns:=" in result["said"] and "/robot/force_controller" in result["said"]
    assert result["left"] == []
