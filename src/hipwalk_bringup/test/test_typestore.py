"""hipwalk_msgs in the Jazzy type store: hashes as rosidl's, definitions as rosbag2's."""
import json

import pytest

from hipwalk_bringup.ros import typestore


def test_hipwalk_type_hashes_equal_what_rosidl_generated():
    """rosidl writes the RIHS01 hash beside each .msg at build time: an independent source."""
    store = typestore.hipwalk_typestore()
    checked = 0
    for msgtype in typestore.HIPWALK_TYPES:
        description = typestore.find_msg_file(msgtype).with_suffix(".json")
        if not description.is_file():
            continue  # source tree only: the build writes the .json
        hashes = json.loads(description.read_text())["type_hashes"]
        expected = next(h["hash_string"] for h in hashes if h["type_name"] == msgtype)
        assert store.hash_rihs01(msgtype) == expected, msgtype
        checked += 1
    if checked == 0:
        pytest.skip("hipwalk_msgs is not built (no .json type descriptions)")


def test_message_definition_is_the_msg_text_with_its_dependencies():
    store = typestore.hipwalk_typestore()
    text = typestore.message_definition(store, "hipwalk_msgs/msg/HipSensors")
    own = typestore.find_msg_file("hipwalk_msgs/msg/HipSensors").read_text()
    assert text.startswith(own.rstrip("\n"))  # comments kept
    assert text.count("=" * 80 + "\nMSG: std_msgs/Header\n") == 1
    assert text.count("=" * 80 + "\nMSG: builtin_interfaces/Time\n") == 1
