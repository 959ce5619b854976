"""bringup's monitor decodes the CDR bytes it takes to what rclpy would have built."""
from __future__ import annotations

import math

import pytest
from rclpy.serialization import serialize_message

from hipwalk_bringup.bag_io import hipwalk_typestore
from hipwalk_bringup.monitor import _type_name
from hipwalk_msgs.msg import ForceState, HipTorque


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
