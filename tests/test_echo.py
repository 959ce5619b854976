"""echo: prints a topic's messages as YAML (the ros2 topic echo stand-in)."""
from __future__ import annotations

import yaml

from hipwalk_control.ros import topics
from hipwalk_msgs.msg import ForceState

from graph import wait_until


def test_echo_prints_force_state_as_yaml(processes, ros_node):
    publisher = ros_node.create_publisher(ForceState, "/hip/force", topics.STATE_QOS)
    try:
        echo = processes.start("hipwalk_bringup", "echo", "/hip/force", "--count", "2")
        message = ForceState(force_desired_n=12.5, force_measured_n=12.0, force_error_n=-0.5,
                             s_n=0.25, boundary_layer_n=15.0, in_boundary_layer=True)
        message.header.frame_id = "hip"

        def printed() -> bool:
            if echo.poll() is None:
                publisher.publish(message)
                return False
            return True

        wait_until(printed, 60.0, lambda: ros_node.spin_once(0.05), "echo to print two messages")
    finally:
        ros_node.destroy_publisher(publisher)
    assert echo.returncode == 0, processes.output("echo")
    documents = [d for d in yaml.safe_load_all(processes.output("echo")) if isinstance(d, dict)]
    assert len(documents) == 2
    assert documents[0]["force_desired_n"] == 12.5
    assert documents[0]["in_boundary_layer"] is True
    assert documents[0]["header"]["frame_id"] == "hip"


def test_echo_names_a_missing_topic(processes):
    echo = processes.start("hipwalk_bringup", "echo", "/no/such/topic", "--wait", "1")
    echo.wait(timeout=60)
    assert echo.returncode == 2
    assert "topic /no/such/topic not found" in processes.output("echo")
