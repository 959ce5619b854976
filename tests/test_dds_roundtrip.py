"""Foundation: a real workspace node exchanges hipwalk_msgs over DDS with this process."""
from __future__ import annotations

from hipwalk_control.ros import topics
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


def test_flush_publishers_waits_until_a_reliable_reader_has_the_message(processes, ros_node,
                                                                        tmp_path):
    """run_node's last step: a stopped reader holds the flush to its bound, a running one
    ends it, and the message then is in its bag."""
    import os
    import signal

    from hipwalk_control.ros.spin import flush_publishers

    from test_recording import read_bag

    pub = ros_node.create_publisher(HipSensors, "/hip/sensors", topics.SENSOR_PUBLISHER_QOS)
    recorder = processes.start("hipwalk_bringup", "record", str(tmp_path), "--name", "bag",
                               "--topic", "/hip/sensors")
    try:
        wait_until(lambda: pub.get_subscription_count() > 0, 60.0, ros_node.spin_once,
                   "the recorder's subscription")
        assert flush_publishers([ros_node], 0.0) == []  # nothing published yet
        os.kill(recorder.pid, signal.SIGSTOP)  # its DDS threads too: no acknowledgement
        try:
            pub.publish(HipSensors(sequence=42))
            assert flush_publishers([ros_node], 0.5) == ["/hip/sensors"]
        finally:
            os.kill(recorder.pid, signal.SIGCONT)
        assert flush_publishers([ros_node], 30.0) == []
    finally:
        ros_node.destroy_publisher(pub)
    assert processes.stop(recorder) == 0, processes.output("record")
    _, messages, _ = read_bag(tmp_path / "bag")
    assert [m.sequence for m in messages["/hip/sensors"]] == [42]
