"""Session-wide test environment: a private ROS domain on localhost."""
from __future__ import annotations

import os
import random
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

# Set before any test imports rclpy, and inherited by every node process.
os.environ["ROS_DOMAIN_ID"] = os.environ.get("HIPWALK_TEST_DOMAIN_ID", str(random.randint(1, 101)))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)

from graph import Processes  # noqa: E402


@pytest.fixture
def processes(tmp_path):
    """Start node processes; all are stopped when the test ends, pass or fail."""
    group = Processes(tmp_path)
    try:
        yield group
    finally:
        group.stop_all()


@pytest.fixture(scope="session")
def ros_node():
    """A test-side rclpy node (this pytest process) with a spin-once helper."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    rclpy.init()
    node = rclpy.create_node("hipwalk_test_probe")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    node.spin_once = lambda timeout_sec=0.05: executor.spin_once(timeout_sec=timeout_sec)
    try:
        yield node
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
