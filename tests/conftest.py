"""Test environment: a private ROS domain on localhost for each test module.

Each module gets a domain of its own, and its own probe node on it:

* A process some test failed to stop, or a subscription it forgot on the
  probe, cannot reach into the next module's graph.
* The graph's processes talk over loopback UDP, not shared memory
  (hipwalk_control.ros.dds.choose_dds_transport); a fresh domain has fresh
  ports all the same.
"""
from __future__ import annotations

import itertools
import os
import random
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
# As bringup and every node do on one host: loopback UDP, no shared memory (the probe,
# and every process a test starts, inherit it).
from hipwalk_control.ros.dds import choose_dds_transport  # noqa: E402

choose_dds_transport()
#: Domains 1..101 (those whose ports fit on Linux), module after module from a random
#: start (HIPWALK_TEST_DOMAIN_ID to choose it), so that two test runs at once rarely meet.
_FIRST_DOMAIN = int(os.environ.get("HIPWALK_TEST_DOMAIN_ID", random.randint(1, 101)))
_module_index = itertools.count()
os.environ["ROS_DOMAIN_ID"] = str(_FIRST_DOMAIN)  # before any test imports rclpy

from graph import Processes  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def ros_domain() -> int:
    """This module's ROS_DOMAIN_ID, inherited by every process its tests start."""
    domain = (_FIRST_DOMAIN - 1 + next(_module_index)) % 101 + 1
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    return domain


@pytest.fixture
def processes(tmp_path):
    """Start node processes; all are stopped when the test ends, pass or fail."""
    group = Processes(tmp_path)
    try:
        yield group
    finally:
        group.stop_all()


#: What a test may leave on the probe node, per kind: (entities, destroy method).
_ENTITY_KINDS = (("subscriptions", "destroy_subscription"), ("publishers", "destroy_publisher"),
                 ("clients", "destroy_client"), ("services", "destroy_service"),
                 ("timers", "destroy_timer"))
_probe: list = []  # the module's probe node, once a test asked for it


def _entities(node) -> set:
    return {entity for kind, _ in _ENTITY_KINDS for entity in getattr(node, kind)}


@pytest.fixture(scope="module")
def ros_node(ros_domain):
    """A test-side rclpy node on the module's domain (this pytest process), with spin_once.

    No test's subscriptions outlive it (``_probe_hygiene``): a forgotten
    subscription on ``/hip/torque`` would go on taking every later graph's
    messages from the one executor, and the next test's probe would fall
    behind its own history (seen in test_hil: sequences past the window
    heard, none inside it).
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = rclpy.create_node("hipwalk_test_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    node.spin_once = lambda timeout_sec=0.05: executor.spin_once(timeout_sec=timeout_sec)
    node.hipwalk_own = _entities(node)  # its parameter services and /parameter_events
    _probe.append(node)
    try:
        yield node
    finally:
        _probe.clear()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


@pytest.fixture(autouse=True)
def _probe_hygiene():
    """After each test, destroy what it created on the probe (not its module fixtures')."""
    before = _entities(_probe[0]) if _probe else None
    yield
    if not _probe:
        return
    node = _probe[0]
    if before is None:  # the probe came after this test began
        before = node.hipwalk_own
    for kind, destroy in _ENTITY_KINDS:
        for entity in list(getattr(node, kind)):
            if entity not in before:
                getattr(node, destroy)(entity)
