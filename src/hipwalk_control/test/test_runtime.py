"""The runtime parameters of a node's process: declared with descriptors, read, refused in one line."""
from __future__ import annotations

import textwrap

from graph import json_lines_of
from hipwalk_control.ros import runtime

#: Declares the runtime parameters on two nodes of one process for each command line
#: given, and prints what each yields (a JSON line: the values, or the refusal).
_SCRIPT = textwrap.dedent("""
    import json, sys
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.node import Node
    from hipwalk_control.ros import runtime
    for args in json.loads(sys.argv[1]):
        rclpy.init(args=["probe", "--ros-args", *args] if args else [])
        nodes = [Node("first"), Node("second")]
        try:
            found = runtime.runtime_of(nodes)
            described = nodes[0].describe_parameter(runtime.REALTIME_PRIORITY)
            result = {"executor": found.executor, "priority": found.realtime_priority,
                      "cpus": list(found.cpus), "read_only": described.read_only,
                      "range": [described.integer_range[0].from_value,
                                described.integer_range[0].to_value],
                      "described": bool(described.description)}
        except (ParameterException, ValueError) as exc:
            result = {"refused": type(exc).__name__, "why": str(exc)}
        print(json.dumps(result), flush=True)
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown()
""")


def _runtime_of(*command_lines: list[str]) -> list[dict]:
    return json_lines_of(_SCRIPT, list(command_lines), domain_id=92)


def test_the_runtime_parameters_come_from_the_command_line_and_are_checked():
    default, given, wrong_type, out_of_range, unknown, negative, differ = _runtime_of(
        [],
        runtime.ros_args(executor="events", realtime_priority=50, cpus=[0, 1]),
        ["-p", f"{runtime.CPUS}:=1"],                      # an integer, not a list
        ["-p", f"{runtime.REALTIME_PRIORITY}:=100"],
        ["-p", f"{runtime.EXECUTOR}:=multi"],
        ["-p", f"{runtime.CPUS}:=[-1]"],
        ["-p", f"second:{runtime.CPUS}:=[1]"],             # one node only: not for a process
    )
    # A node started on its own: rclpy's Python executor, the normal scheduler, every CPU.
    assert default == {"executor": "single", "priority": 0, "cpus": [], "read_only": True,
                       "range": [0, 99], "described": True}
    assert (given["executor"], given["priority"], given["cpus"]) == ("events", 50, [0, 1])
    assert wrong_type["refused"] == "InvalidParameterTypeException"
    assert out_of_range["refused"] == "InvalidParameterValueException"
    assert unknown == {"refused": "ValueError",
                       "why": "runtime.executor:='multi': expected one of single, events"}
    assert negative["refused"] == "ValueError" and "distinct CPU numbers" in negative["why"]
    assert differ["refused"] == "ValueError" and "whole process" in differ["why"]


def test_the_arguments_bringup_passes_name_only_the_values_given():
    assert runtime.ros_args() == []
    assert runtime.ros_args(executor="single") == ["-p", "runtime.executor:=single"]
    assert runtime.ros_args(realtime_priority=50, cpus=[3]) == [
        "-p", "runtime.realtime_priority:=50", "-p", "runtime.cpus:=[3]"]
