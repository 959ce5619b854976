"""sim_node on its own: lockstep resend semantics and realtime mode."""
from __future__ import annotations

import json
import time

import numpy as np

from hipwalk_control.ros import topics
from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR
from hipwalk_msgs.msg import HipSensors, HipTorque, ValveCommand

from graph import Recorder, wait_until


def test_lockstep_waits_for_the_command_and_resends_a_sample_left_unanswered(processes, ros_node):
    centre_a = load_config(CONFIG_DIR).actuator.valve_current_center_a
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


def _realtime_loop(processes, ros_node, *sim_parameters: str):
    """controllers_node, then a realtime sim_node; returns (the hip/torque recorder, the sim)."""
    events = ["-p", "runtime.executor:=events"]
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    processes.start("hipwalk_control", "controllers_node", "--ros-args", *events)
    wait_until(lambda: torque.subscription.get_publisher_count() > 0, 60.0, ros_node.spin_once,
               "controllers_node")
    parameters = [item for name in ("timing_mode:=realtime", "min_sensor_subscribers:=1",
                                    *sim_parameters) for item in ("-p", name)]
    sim = processes.start("hipwalk_sim", "sim_node", "--ros-args", *parameters, *events)
    return torque, sim


def test_realtime_mode_runs_on_the_wall_clock_and_tracks(processes, ros_node, tmp_path):
    # As bringup runs a realtime graph (combined controllers, EventsExecutor): with the two
    # controllers as separate processes on the Python executor a period costs ~1.8 ms of
    # CPU on two cores, and a loaded machine then misses nearly every deadline (seen: 98 %).
    stats_file, missed_file = tmp_path / "stats.json", tmp_path / "missed.json"
    torque, sim = _realtime_loop(processes, ros_node, "duration_s:=2.5",
                                 f"stats_file:={stats_file}", f"missed_file:={missed_file}")
    wait_until(lambda: sim.poll() is not None, 60.0, ros_node.spin_once, "the sim to finish")
    ros_node.destroy_subscription(torque.subscription)
    assert sim.returncode == 0, processes.output("sim_node")
    # The record of the missed deadlines (bench/bench_own_misses.py --trace): one entry per
    # late answer, each published before it was answered and before the next sample.
    stats, missed = json.loads(stats_file.read_text()), json.loads(missed_file.read_text())
    assert missed["loop_tid"] > 0 and missed["period_s"] == 1e-3, missed
    entries = missed["legs"]["leg"]
    late = stats["legs"]["leg"]["missed_pct"] * stats["legs"]["leg"]["samples"] / 100.0
    assert len(entries) <= round(late), (len(entries), late)
    for _, published_s, next_s, answered_s in entries:
        assert published_s < answered_s and (next_s is None or published_s < next_s), entries
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                       for m in torque.messages.values()])
    assert abs(stamps.max() - time.time()) < 30.0  # wall-clock stamps, not simulated time
    late = [m for k, m in torque.messages.items() if k >= 1000]
    # Most periods answered (the exact share is a benchmark figure).
    assert len(late) > 500, (len(late), processes.output("sim_node"))
    # Realtime depends on machine load (late commands disturb the loop), so the
    # bound is loose; lockstep is where exact tracking is tested.
    errors = np.array([m.theta1_error_rad for m in late])
    # Untracked, the RMS error would be ~0.21 rad; seen here 0.004-0.044 with load, and
    # 0.007-0.084 with two busy loops on the two cores (62 % of deadlines missed in the
    # worst): half the untracked error still tells a closed loop from an open one.
    rms = np.sqrt(np.mean(errors ** 2))
    print(f"\nrealtime: RMS theta1 error {rms:.4f} rad over {len(late)} answered periods")
    assert rms < 0.1, (rms, processes.output("sim_node"))


def test_a_realtime_sim_stopped_by_ctrl_c_ends_quietly(processes, ros_node):
    # Its loop thread publishes every period: it must end before the node is flushed and
    # destroyed (it used to publish into the destroyed node and log "realtime loop failed").
    torque, sim = _realtime_loop(processes, ros_node)
    wait_until(lambda: len(torque.messages) > 300, 60.0, ros_node.spin_once, "the loop to run")
    ros_node.destroy_subscription(torque.subscription)
    code = processes.stop(sim)
    output = processes.output("sim_node")
    assert code == 0, output
    for sign in ("realtime loop failed", "Traceback", "InvalidHandle"):
        assert sign not in output, output


def test_lockstep_takes_the_first_command_for_a_sample_as_its_answer(processes, ros_node, tmp_path):
    """A second command for an answered sample (here the safe state, as the force node
    sends when a stall of the sim looks like sensor loss to it) must not replace the answer,
    also while the other leg's answer is still missing."""
    centre_a = load_config(CONFIG_DIR).actuator.valve_current_center_a
    publishers = {leg: ros_node.create_publisher(ValveCommand, f"/{leg}/hip/valve_command",
                                                 topics.COMMAND_PUBLISHER_QOS)
                  for leg in ("left", "right")}
    received: dict[str, list[int]] = {"left": [], "right": []}
    held: list[ValveCommand] = []  # the right leg's answer to sample 3, sent after the left's two

    def answer(leg: str, sample: HipSensors) -> None:
        received[leg].append(sample.sequence)
        command = ValveCommand(header=sample.header, sequence=sample.sequence,
                               valve_current_a=centre_a, enable=True)
        if sample.sequence != 3:
            publishers[leg].publish(command)
        elif leg == "right":
            held.append(command)
        if leg == "left" and sample.sequence == 3:
            publishers["left"].publish(command)
            publishers["left"].publish(ValveCommand(header=sample.header, sequence=3,
                                                    valve_current_a=centre_a, enable=False))
        if sample.sequence == 3 and held and 3 in received["left"]:
            time.sleep(0.05)  # both of the left's commands reach the sim first
            publishers["right"].publish(held[-1])

    subscriptions = [ros_node.create_subscription(HipSensors, f"/{leg}/hip/sensors",
                                                  lambda m, leg=leg: answer(leg, m),
                                                  topics.SENSOR_QOS)
                     for leg in ("left", "right")]
    events_file = tmp_path / "events.jsonl"
    try:
        sim = processes.start("hipwalk_sim", "sim_node", "--ros-args", "-p", "duration_s:=0.01",
                              "-p", "legs:=['left', 'right']", "-p", f"events_file:={events_file}")
        wait_until(lambda: sim.poll() is not None, 60.0, ros_node.spin_once, "the sim to finish")
    finally:
        for subscription in subscriptions:
            ros_node.destroy_subscription(subscription)
        for publisher in publishers.values():
            ros_node.destroy_publisher(publisher)
    assert sim.returncode == 0, processes.output("sim_node")
    # (A sample lost on the way, best effort, is sent again: each seen at least once.)
    assert sorted(set(received["left"])) == sorted(set(received["right"])) == list(range(10)), \
        received
    events = [json.loads(line) for line in events_file.read_text().splitlines()]
    # Each valve: commanded from sample 0 on, never safe in between.
    assert [(e["leg"], e["event"]) for e in events if e["event"] != "reason"] == \
        [("left", "active"), ("right", "active")], events
