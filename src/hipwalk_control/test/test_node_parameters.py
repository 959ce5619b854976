"""A node's own parameters: declared from the schema, typed, checked, refused in one line."""
from __future__ import annotations

import textwrap

import pytest

from graph import json_lines_of
from hipwalk_control.core.config import read_schema
from hipwalk_control.core.params import ConfigError
from hipwalk_control.ros.node_parameters import node_specs
from source_tree import CONFIG_DIR

#: Declares sim_node's own parameters on a node for each command line given and prints
#: what they yield (a JSON line: the values and one descriptor, or the refusal).
_SCRIPT = textwrap.dedent("""
    import json, sys
    import rclpy
    from rclpy.node import Node
    from hipwalk_control.core.params import ConfigError
    from hipwalk_control.ros.node_parameters import declare_node_parameters
    from hipwalk_sim.ros.sim_node import OWN_PARAMETERS
    for args in json.loads(sys.argv[1]):
        rclpy.init(args=["probe", "--ros-args", *args] if args else [])
        node = Node("sim")
        try:
            values = declare_node_parameters(node, "sim_node", OWN_PARAMETERS, read_only=False)
            described = node.describe_parameter("duration_s")
            result = {"values": values, "description": described.description}
        except ConfigError as exc:
            result = {"refused": str(exc)}
        print(json.dumps(result), flush=True)
        node.destroy_node()
        rclpy.shutdown()
""")


def _declared(*command_lines: list[str]) -> list[dict]:
    return json_lines_of(_SCRIPT, list(command_lines), domain_id=93)


def test_the_defaults_are_the_schemas_and_the_command_line_is_typed_and_checked():
    default, given, wrong_type, refused, unknown_mode = _declared(
        [],
        ["-p", "duration_s:=5", "-p", "legs:=[left, right]", "-p", "joint_state_divider:=4"],
        ["-p", "joint_state_divider:=2.5"],
        ["-p", "duration_s:=-1.0"],
        ["-p", "timing_mode:=fast"],
    )
    specs = read_schema(CONFIG_DIR)["nodes.sim_node"]
    assert default["values"] == {name: spec.default_value for name, spec in specs.items()}
    assert default["description"] == specs["duration_s"].description + " [s]"
    # An integer is as good as a double (dynamic typing), and arrays come back as lists.
    assert given["values"]["duration_s"] == 5.0 and isinstance(given["values"]["duration_s"], float)
    assert given["values"]["legs"] == ["left", "right"]
    assert given["values"]["joint_state_divider"] == 4
    assert wrong_type == {"refused": "sim_node.joint_state_divider must be an int, got 2.5"}
    assert refused == {"refused": "sim_node.duration_s must be >= 0, got -1.0"}
    assert unknown_mode == {"refused": "sim_node.timing_mode must be one of lockstep, realtime, "
                                       "got 'fast'"}


@pytest.mark.parametrize("reads, words", [
    (("legs",), "mirror_gait"),                                   # not read: a stale entry
    (("mirror_gait", "amplitude"), "no entry for amplitude"),      # read, not declared
])
def test_the_schema_must_declare_exactly_what_the_node_reads(reads, words):
    with pytest.raises(ConfigError, match=f"nodes.trajectory_node: .*{words}"):
        node_specs("trajectory_node", reads, read_schema(CONFIG_DIR))
