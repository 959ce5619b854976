"""bringup's monitor: decodes the CDR bytes it takes as rclpy would; yields only its batch thread."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap

import pytest
from rclpy.serialization import serialize_message

from hipwalk_bringup.ros.typestore import hipwalk_typestore
from hipwalk_bringup.ros.monitor import _type_name
from hipwalk_msgs.msg import ForceState, HipTorque
from source_tree import CONFIG_DIR


def _filled(msg_type):
    msg = msg_type()
    msg.header.frame_id = "left_hip"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345_678_901
    msg.sequence = 4_000_000_123
    for i, (name, kind) in enumerate(msg.get_fields_and_field_types().items()):
        if kind == "double":
            setattr(msg, name, math.pi * (i + 1) * (-1) ** i)
        elif kind == "boolean":
            setattr(msg, name, i % 2 == 0)
    return msg


@pytest.mark.parametrize("msg_type", [HipTorque, ForceState])
def test_every_field_decodes_to_the_value_rclpy_serialised(msg_type):
    msg = _filled(msg_type)
    decoded = hipwalk_typestore().deserialize_cdr(serialize_message(msg), _type_name(msg_type))
    assert decoded.header.frame_id == "left_hip"
    assert (decoded.header.stamp.sec, decoded.header.stamp.nanosec) == (12, 345_678_901)
    for name in msg.get_fields_and_field_types():
        if name != "header":
            assert getattr(decoded, name) == getattr(msg, name), name


def test_type_name_is_the_ros_2_name():
    assert _type_name(HipTorque) == "hipwalk_msgs/msg/HipTorque"


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
def test_yield_puts_the_batch_thread_under_sched_idle_and_nothing_else():
    # In a process of its own: an unprivileged thread cannot leave SCHED_IDLE.
    script = textwrap.dedent("""
        import json, os, threading
        import rclpy
        from hipwalk_bringup.ros.monitor import Monitor
        import sys
        from hipwalk_control.core.config import load_config
        rclpy.init(args=[])
        monitor = Monitor([""], load_config(sys.argv[1]), 1.0)
        said = monitor.yield_cpu()
        taker = [t for t in threading.enumerate() if t.name == "monitor_take"][0]
        policies = {int(t): os.sched_getscheduler(int(t)) for t in os.listdir("/proc/self/task")}
        idle = [tid for tid, policy in policies.items() if policy == os.SCHED_IDLE]
        monitor.stop_taking()
        alive = taker.is_alive()
        monitor.destroy_node()
        rclpy.try_shutdown()
        print(json.dumps({"said": said, "idle": idle, "taker": taker.native_id,
                          "threads": len(policies), "alive_after_stop": alive}))
    """)
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    out = subprocess.run([sys.executable, "-c", script, str(CONFIG_DIR)], capture_output=True, text=True,
                         timeout=120, check=True, env=env).stdout
    result = json.loads(out.strip().splitlines()[-1])
    assert result["said"] == "the monitor takes its batches under SCHED_IDLE"
    assert result["idle"] == [result["taker"]]
    assert result["threads"] > 2  # the main thread and the DDS threads stay normal
    assert result["alive_after_stop"] is False
