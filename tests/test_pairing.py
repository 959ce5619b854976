"""The force node pairs every sample it took with its torque, however late it runs.

A force node steps only on a sample and the torque computed from that very
sample. A node that takes its messages late (a loaded machine, a process
just restarted) finds, at each wake, torques newer than the ones its stored
samples need: with a depth-1 torque reader the torque of each stored sample
was replaced before the node could take it, and the node never paired
again (a restarted force node that stayed silent for minutes, its
trajectory node tracking on). The test makes that lateness exact: the force
node is stopped (SIGSTOP) while each burst is published, so that it always
finds the torque of its newest sample followed by one it has no sample for.
"""
from __future__ import annotations

import os
import signal
import time

from hipwalk_control.ros import topics
from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR
from hipwalk_msgs.msg import HipSensors, HipTorque, ValveCommand

from graph import wait_until

CONFIG = load_config(CONFIG_DIR)


def test_a_force_node_a_torque_behind_still_answers_the_samples_it_took(processes, ros_node):
    answers: dict[int, ValveCommand] = {}
    valve = ros_node.create_subscription(
        ValveCommand, "/hip/valve_command",
        lambda m: answers.__setitem__(m.sequence, m) if m.enable else None,
        topics.COMMAND_PUBLISHER_QOS)
    sensors = ros_node.create_publisher(HipSensors, "/hip/sensors", topics.SENSOR_PUBLISHER_QOS)
    torques = ros_node.create_publisher(HipTorque, "/hip/torque", topics.STATE_QOS)
    force = processes.start("hipwalk_control", "force_node")
    wait_until(lambda: sensors.get_subscription_count() >= 1
               and torques.get_subscription_count() >= 1
               and valve.get_publisher_count() > 0, 60.0, ros_node.spin_once, "the force node")
    t0_ns = time.time_ns()

    def sample(k: int) -> HipSensors:
        msg = HipSensors(sequence=k, chamber_1_pressure_pa=3.0e5, chamber_2_pressure_pa=3.0e5,
                         piston_position_m=CONFIG.actuator.stroke_m / 2, knee_angle_rad=0.0)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t0_ns + k * 1_000_000,
                                                                1_000_000_000)
        return msg

    def torque(k: int) -> HipTorque:
        return HipTorque(header=sample(k).header, sequence=k, hip_torque_nm=0.1)

    # Burst k (the node stopped): sample 2k, torque 2k-2 (for the sample of the
    # previous burst), torque 2k-1 (no sample has that number). A reader that keeps
    # only the newest torque finds 2k-1 alone once it runs again; one that keeps
    # every torque answers sample 2k-2. Each burst waits for its answer (bounded,
    # then on to the next). Which of two ready messages the node takes first is up
    # to DDS and the executor, so a single burst could go either way; the count
    # cannot: with two busy loops on the cores a deep reader answered 15 of 15
    # bursts, a depth-1 reader 0 of 15 (two runs each).
    bursts = 16
    try:
        for k in range(1, bursts + 1):
            os.kill(force.pid, signal.SIGSTOP)
            sensors.publish(sample(2 * k))
            torques.publish(torque(2 * k - 2))
            torques.publish(torque(2 * k - 1))
            ros_node.spin_once(timeout_sec=0.05)  # the writes leave this process
            os.kill(force.pid, signal.SIGCONT)
            try:
                wait_until(lambda: 2 * k - 2 in answers, 5.0 if k > 1 else 1.0,
                           ros_node.spin_once, f"the answer to sample {2 * k - 2}")
            except AssertionError:
                pass  # counted below
    finally:
        os.kill(force.pid, signal.SIGCONT)
    ros_node.destroy_subscription(valve)
    answered = sorted(answers)
    print(f"\n{len(answered)} of {bursts - 1} bursts answered: {answered}")
    assert len(answered) >= (bursts - 1) // 2, (
        f"{len(answered)} of {bursts - 1} bursts answered ({answered}); the force node "
        f"said:\n{processes.output('force_node')}")
    # Every answer is for a sample, with its own torque, never for a torque alone.
    assert all(sequence % 2 == 0 for sequence in answered), answered
    assert force.poll() is None
