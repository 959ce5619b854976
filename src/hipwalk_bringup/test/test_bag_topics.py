"""The graph's topics a recorder records: per leg, shared, and a selection of them."""
from hipwalk_bringup.ros import bag_topics

PER_LEG = [("hip/sensors", "hipwalk_msgs/msg/HipSensors", False, 1),
           ("hip/torque", "hipwalk_msgs/msg/HipTorque", True, 1000),
           ("joint_states", "sensor_msgs/msg/JointState", False, 1)]
SHARED = [("/clock", "rosgraph_msgs/msg/Clock", True, 1)]

def test_graph_topics_per_leg_and_selection():
    one = bag_topics.graph_topics(bag_topics.leg_names(1), PER_LEG, SHARED)
    assert [t.name for t in one] == ["/hip/sensors", "/hip/torque", "/joint_states", "/clock"]
    two = bag_topics.graph_topics(bag_topics.leg_names(2), PER_LEG, SHARED)
    assert [t.name for t in two][:3] == ["/left/hip/sensors", "/left/hip/torque",
                                         "/left/joint_states"]
    assert {t.leg for t in two} == {"left", "right", None}
    assert [t.role for t in two if t.leg == "right"] == ["sensors", "torque", "joint_states"]
    assert bag_topics.select_topics(two, None) == (two, [])
    chosen, unknown = bag_topics.select_topics(two, ["/right/hip/torque", "clock", "/tf", "/clock"])
    assert [t.name for t in chosen] == ["/right/hip/torque", "/clock"]
    assert unknown == ["/tf"]
