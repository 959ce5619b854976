"""sim_node on its own: lockstep resend semantics and realtime mode."""
from __future__ import annotations

import time

import numpy as np

from hipwalk_control import topics
from hipwalk_control.params import load_config
from hipwalk_msgs.msg import HipSensors, HipTorque, ValveCommand

from graph import wait_until
from test_graph_lockstep import Recorder


def test_lockstep_waits_for_the_command_and_resends_a_sample_left_unanswered(processes, ros_node):
    centre_a = load_config().actuator.valve_current_center_a
    received: list[HipSensors] = []
    skipped: set[int] = set()
    commands = ros_node.create_publisher(ValveCommand, "/hip/valve_command", topics.COMMAND_QOS)

    def answer(sample: HipSensors) -> None:
        received.append(sample)
        if sample.sequence == 5 and 5 not in skipped:
            skipped.add(5)  # leave sample 5 unanswered once
            return
        commands.publish(ValveCommand(header=sample.header, sequence=sample.sequence,
                                      valve_current_a=centre_a, enable=True))

    sensors = ros_node.create_subscription(HipSensors, "/hip/sensors", answer, topics.SENSOR_QOS)
    try:
        sim = processes.start("hipwalk_sim", "sim_node", "--ros-args", "-p", "duration_s:=0.02",
                              "-p", "lockstep_timeout_s:=0.3")
        wait_until(lambda: sim.poll() is not None, 60.0, ros_node.spin_once, "the sim to finish")
    finally:
        ros_node.destroy_subscription(sensors)
        ros_node.destroy_publisher(commands)
    assert sim.returncode == 0
    sequences = [m.sequence for m in received]
    assert sequences == list(range(6)) + list(range(5, 20)), sequences
    first, again = received[5], received[6]
    assert (first.header.stamp, first.piston_position_m, first.chamber_1_pressure_pa) == \
        (again.header.stamp, again.piston_position_m, again.chamber_1_pressure_pa)
    assert "no valve command for sample 5" in processes.output("sim_node")


def test_realtime_mode_runs_on_the_wall_clock_and_tracks(processes, ros_node):
    # As bringup runs a realtime graph (combined controllers, EventsExecutor): with the two
    # controllers as separate processes on the Python executor a period costs ~1.8 ms of
    # CPU on two cores, and a loaded machine then misses nearly every deadline (seen: 98 %).
    events = {"HIPWALK_EXECUTOR": "events"}
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    processes.start("hipwalk_control", "controllers_node", env=events)
    wait_until(lambda: torque.subscription.get_publisher_count() > 0, 60.0, ros_node.spin_once,
               "controllers_node")
    sim = processes.start("hipwalk_sim", "sim_node", "--ros-args", "-p", "timing_mode:=realtime",
                          "-p", "duration_s:=2.5", "-p", "min_sensor_subscribers:=1", env=events)
    wait_until(lambda: sim.poll() is not None, 60.0, ros_node.spin_once, "the sim to finish")
    ros_node.destroy_subscription(torque.subscription)
    assert sim.returncode == 0, processes.output("sim_node")
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                       for m in torque.messages.values()])
    assert abs(stamps.max() - time.time()) < 30.0  # wall-clock stamps, not simulated time
    late = [m for k, m in torque.messages.items() if k >= 1000]
    # Most periods answered (the exact share is a benchmark figure).
    assert len(late) > 500, (len(late), processes.output("sim_node"))
    # Realtime depends on machine load (late commands disturb the loop), so the
    # bound is loose; lockstep is where exact tracking is tested.
    errors = np.array([m.theta1_error_rad for m in late])
    # Untracked, the RMS error would be ~0.21 rad; seen here 0.004-0.044 with load.
    rms = np.sqrt(np.mean(errors ** 2))
    assert rms < 0.08, (rms, processes.output("sim_node"))
