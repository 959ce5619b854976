"""Foundation: a real workspace node exchanges hipwalk_msgs over DDS with this process."""
from __future__ import annotations

from hipwalk_control import topics
from hipwalk_msgs.msg import HipSensors, HipTorque

from graph import wait_until


def test_trajectory_node_answers_a_sensor_sample(processes, ros_node):
    node = processes.start("hipwalk_control", "trajectory_node")
    received: list[HipTorque] = []
    sub = ros_node.create_subscription(HipTorque, "/hip/torque", received.append, topics.COMMAND_QOS)
    pub = ros_node.create_publisher(HipSensors, "/hip/sensors", topics.SENSOR_QOS)
    try:
        wait_until(lambda: pub.get_subscription_count() > 0 and sub.get_publisher_count() > 0,
                   30.0, ros_node.spin_once, "discovery of trajectory_node")
        sample = HipSensors()
        sample.header.frame_id = "hip"
        sample.sequence = 7
        sample.chamber_1_pressure_pa = 3.5e5
        sample.chamber_2_pressure_pa = 3.5e5
        sample.piston_position_m = 0.05
        sample.knee_angle_rad = 0.0

        def answered() -> bool:
            if not received:
                pub.publish(sample)  # best effort: repeat until answered
            return bool(received)

        wait_until(answered, 30.0, ros_node.spin_once, "a HipTorque answer")
    finally:
        ros_node.destroy_subscription(sub)
        ros_node.destroy_publisher(pub)
    answer = received[0]
    assert answer.sequence == 7
    assert answer.header.frame_id == "hip"
    assert answer.boundary_layer_radps > 0.0
    # theta1 from the piston through the lever geometry, within the working range.
    assert -0.6 < answer.theta1_rad < 0.6
    assert node.poll() is None, processes.output("trajectory_node")
