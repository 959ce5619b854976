"""Valve commands that are applied are reported: clamped currents, a second publisher.

The sim in lockstep (its outcome does not depend on the machine's load),
this test answering its samples as the leg's force controller (a node of
that name in this process) or as the only commander; and the emulated
Arduino with the real driver. A second publisher sending +1e6 A or -5 A was
applied saturated while ``/diagnostics`` stayed OK "commanded".
"""
from __future__ import annotations

import json
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray

from hipwalk_control.core import safety
from hipwalk_control.ros import topics
from hipwalk_control.core.config import driver_section, load_config
from source_tree import CONFIG_DIR
from hipwalk_msgs.msg import HipSensors, ValveCommand

from graph import wait_until

CONFIG = load_config(CONFIG_DIR)
CENTRE_A = CONFIG.actuator.valve_current_center_a
DRIVER = driver_section(CONFIG_DIR)
LOW_A, HIGH_A = float(DRIVER["current_min_a"]), float(DRIVER["current_max_a"])
SIM_VALVE = "sim: hip valve"


def read_events(path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


class Diagnostics:
    """Every status of /diagnostics heard, as dicts (level, message and the key-values)."""

    def __init__(self, node) -> None:
        self.seen: list[dict] = []
        self.subscription = node.create_subscription(
            DiagnosticArray, "/diagnostics", self._take, topics.STATE_QOS)

    def _take(self, msg: DiagnosticArray) -> None:
        self.seen.extend({"name": s.name, "level": s.level[0], "message": s.message,
                          **{v.key: v.value for v in s.values}} for s in msg.status)

    def any(self, name: str, predicate) -> bool:
        return any(s["name"] == name and predicate(s) for s in self.seen)


class Leg:
    """Answers the lockstep sim's samples on /hip/valve_command: ``plan`` maps a sample to
    (who, current); every other sample gets the centre current from ``controller``.
    A sample in ``hold`` is not answered (the sim waits, its state stays)."""

    def __init__(self, ros_node, controller) -> None:
        self.samples: list[HipSensors] = []
        self.plan: dict[int, tuple[object, float]] = {}
        self.hold: set[int] = set()
        self.controller = controller
        self.subscription = ros_node.create_subscription(HipSensors, "/hip/sensors", self._answer,
                                                         topics.SENSOR_QOS)

    def _answer(self, sample: HipSensors) -> None:
        self.samples.append(sample)
        if sample.sequence in self.hold:
            return
        who, current = self.plan.get(sample.sequence, (self.controller, CENTRE_A))
        who.publish(ValveCommand(header=sample.header, sequence=sample.sequence,
                                 valve_current_a=current, enable=True))

    def newest(self) -> int:
        return max((s.sequence for s in self.samples), default=-1)


def test_out_of_range_currents_are_clamped_applied_and_warned_with_their_count(
        processes, ros_node, tmp_path):
    """This test commands the leg alone (the probe), the sim takes every command."""
    events_path = tmp_path / "events.jsonl"
    commands = ros_node.create_publisher(ValveCommand, "/hip/valve_command",
                                         topics.COMMAND_PUBLISHER_QOS)
    leg = Leg(ros_node, commands)
    leg.plan = {20: (commands, 1.0e6), 21: (commands, -5.0)}
    leg.hold = {21, 22}
    diagnostics = Diagnostics(ros_node)
    try:
        processes.start("hipwalk_sim", "sim_node", "--ros-args", "-p",
                        f"events_file:={events_path}", "-p", "lockstep_timeout_s:=0.5")
        wait_until(lambda: leg.newest() >= 21, 60.0, ros_node.spin_once, "sample 21")
        # Held at sample 21: the plant got sample 20's command, clamped, and the valve
        # says so with the count (within a diagnostics period).
        wait_until(lambda: diagnostics.any(SIM_VALVE, lambda s: s["sample"] == "21"
                                           and s["command_current_a"] == f"{HIGH_A:.6f}"
                                           and s["clamped"] == "1"
                                           and s["level"] == 1), 30.0, ros_node.spin_once,
                   "the clamped current applied and warned")
        leg.hold.discard(21)
        ros_node.spin_once(timeout_sec=0.0)
        wait_until(lambda: diagnostics.any(SIM_VALVE, lambda s: s["sample"] == "22"
                                           and s["command_current_a"] == f"{LOW_A:.6f}"
                                           and s["clamped"] == "2"), 60.0, ros_node.spin_once,
                   "the second clamped current applied")
        leg.hold.clear()
        at = leg.newest()
        wait_until(lambda: leg.newest() > at + 50, 60.0, ros_node.spin_once, "50 samples more")
        # No more clamps: the next report is OK again.
        count = len(diagnostics.seen)
        wait_until(lambda: any(s["name"] == SIM_VALVE and s["level"] == 0
                               and s["message"] == "commanded"
                               for s in diagnostics.seen[count:]), 30.0, ros_node.spin_once,
                   "the valve OK again")
    finally:
        ros_node.destroy_subscription(leg.subscription)
        ros_node.destroy_subscription(diagnostics.subscription)
        ros_node.destroy_publisher(commands)
    warned = [s for s in diagnostics.seen if s["name"] == SIM_VALVE and s["level"] == 1]
    assert any(f"1 command(s) outside {LOW_A:g} .. {HIGH_A:g} A clamped" in s["message"]
               for s in warned), warned
    assert all(s["state"] == "commanded" for s in warned), warned  # applied, not refused
    # Applied: no transition of the valve at those samples.
    assert not [e for e in read_events(events_path) if e["k"] in (20, 21)]
    log = processes.output("sim_node")
    assert "valve current 1e+06 A (sample 20) outside 0.004 .. 0.02 A: clamped" in log, log


@pytest.mark.parametrize("policy", ["report", "refuse"])
def test_a_second_publisher_of_the_valve_command_is_named_and_refused_if_so_configured(
        processes, ros_node, tmp_path, policy):
    """This test is the leg's force controller (a node of that name); an intruder joins."""
    events_path = tmp_path / "events.jsonl"
    context = ros_node.context
    controller_node = rclpy.create_node(topics.VALVE_COMMAND_WRITER, context=context)
    intruder_node = rclpy.create_node("intruder", context=context)
    controller = controller_node.create_publisher(ValveCommand, "/hip/valve_command",
                                                  topics.COMMAND_PUBLISHER_QOS)
    leg = Leg(ros_node, controller)
    diagnostics = Diagnostics(ros_node)
    intruder = None
    try:
        processes.start("hipwalk_sim", "sim_node", "--ros-args", "-p",
                        f"events_file:={events_path}", "-p", "lockstep_timeout_s:=0.5",
                        "-p", f"control.foreign_valve_commands:={policy}")
        wait_until(lambda: leg.newest() >= 30, 60.0, ros_node.spin_once, "30 samples")
        assert not diagnostics.any(SIM_VALVE, lambda s: s["unexpected_publishers"] != "none")
        intruder = intruder_node.create_publisher(ValveCommand, "/hip/valve_command",
                                                  topics.COMMAND_PUBLISHER_QOS)
        wait_until(lambda: diagnostics.any(SIM_VALVE, lambda s: s["unexpected_publishers"]
                                           == "/intruder" and s["level"] == 1), 60.0,
                   ros_node.spin_once, "the intruder named on /diagnostics")
        # The intruder answers ten samples, out of range, where the controller does not.
        first = leg.newest() + 5
        leg.plan = {k: (intruder, 1.0e6 if k % 2 else -5.0) for k in range(first, first + 10)}
        wait_until(lambda: leg.newest() >= first + 20, 60.0, ros_node.spin_once,
                   "the intruder's samples answered")
        intruder_node.destroy_publisher(intruder)
        intruder = None
        gone = leg.newest()
        # (The command answering the newest sample may already meet the intruder gone.)
        wait_until(lambda: any(e["event"] == "active" and e["k"] > first + 9
                               for e in read_events(events_path)) if policy == "refuse"
                   else leg.newest() > gone + 20, 60.0, ros_node.spin_once,
                   "commands taken again after the intruder left")
        count = len(diagnostics.seen)
        wait_until(lambda: any(s["name"] == SIM_VALVE and s["unexpected_publishers"] == "none"
                               for s in diagnostics.seen[count:]), 30.0, ros_node.spin_once,
                   "the intruder gone from /diagnostics")
    finally:
        if intruder is not None:
            intruder_node.destroy_publisher(intruder)
        ros_node.destroy_subscription(leg.subscription)
        ros_node.destroy_subscription(diagnostics.subscription)
        controller_node.destroy_node()
        intruder_node.destroy_node()
    named = [s for s in diagnostics.seen
             if s["name"] == SIM_VALVE and s["unexpected_publishers"] == "/intruder"]
    assert named and all(s["level"] >= 1 and "/intruder" in s["message"] for s in named), named
    last = [s for s in diagnostics.seen if s["name"] == SIM_VALVE][-1]
    events = read_events(events_path)
    log = processes.output("sim_node")
    assert "unexpected publisher(s) of /hip/valve_command: /intruder" in log, log
    if policy == "report":
        # Applied: clamped (and counted), the valve commanded throughout.
        assert int(last["clamped"]) == 10 and last["foreign_refused"] == "0", last
        assert [e["event"] for e in events] == ["active"], events
        windows = [s for s in diagnostics.seen
                   if s["name"] == SIM_VALVE and s["clamped_since_last_report"] != "0"]
        assert sum(int(s["clamped_since_last_report"]) for s in windows) == 10, windows
        assert all(s["level"] == 1 and f"{s['clamped_since_last_report']} command(s) outside"
                   in s["message"] for s in windows), windows
    else:
        # Refused, the intruder's and the controller's alike, while the intruder published:
        # the valve safe for it, the plant never got an intruder's current.
        assert last["clamped"] == "0" and int(last["foreign_refused"]) >= 10, last
        refused = [e for e in events if e["reason"] == safety.FOREIGN]
        assert refused and refused[0]["event"] == "safe", events
        assert refused[0]["k"] < first and events[-1]["event"] == "active", events
        assert not [e for e in events if e["event"] == "active"
                    and refused[0]["k"] < e["k"] <= first + 9], events
        assert all("every command refused" in s["message"] for s in named), named
        # (Named as the graph knew it then: a node's name can come after its publisher.)
        assert "publish(es) this leg's valve command too" in log, log


DRIVER_VALVE = "arduino_driver: hip valve"


def test_the_driver_clamps_and_warns_names_a_second_publisher_and_refuses_it_if_so_configured(
        processes, ros_node, tmp_path):
    """Emulated Arduino + real driver (``control.foreign_valve_commands: refuse``); this
    test is the leg's force controller, streaming commands as one does."""
    link, events_path = tmp_path / "arduino", tmp_path / "events.jsonl"
    processes.start("hipwalk_driver", "arduino_emulator", "--link", str(link),
                    "--events", str(events_path))
    wait_until(link.is_symlink, 60.0, what="the emulator's pty")
    context = ros_node.context
    controller_node = rclpy.create_node(topics.VALVE_COMMAND_WRITER, context=context)
    intruder_node = rclpy.create_node("intruder", context=context)
    commands = controller_node.create_publisher(ValveCommand, "/hip/valve_command",
                                                topics.COMMAND_PUBLISHER_QOS)
    diagnostics = Diagnostics(ros_node)
    intruder = None

    def stream(seconds: float, current_a: float = CENTRE_A + 0.001) -> None:
        deadline = time.monotonic() + seconds  # a controller's commands, every 5 ms
        while time.monotonic() < deadline:
            commands.publish(ValveCommand(valve_current_a=current_a, enable=True))
            ros_node.spin_once(timeout_sec=0.005)

    def transitions(after_ns: int = 0) -> list[dict]:
        return [e for e in read_events(events_path)
                if e.get("event") in ("safe", "active") and e["wall_ns"] > after_ns]

    def stream_until(predicate, what: str, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            stream(0.1)

    try:
        processes.start("hipwalk_driver", "driver_node", "--ros-args", "-p",
                        f"driver.port:={link}", "-p", "control.foreign_valve_commands:=refuse")
        wait_until(lambda: commands.get_subscription_count() > 0, 60.0, ros_node.spin_once,
                   "the driver")
        stream_until(lambda: transitions() and transitions()[-1]["event"] == "active",
                     "the valve commanded")
        stream(0.2, current_a=1.0)  # far above 20 mA: clamped
        stream_until(lambda: diagnostics.any(DRIVER_VALVE, lambda s: s["level"] == 1
                                             and "command(s) outside" in s["message"]
                                             and int(s["commands_clamped"]) >= 1),
                     "the clamped commands warned with their count")
        # A second publisher: named, and every command of the leg refused (the leg safe).
        joined_ns = time.monotonic_ns()
        intruder = intruder_node.create_publisher(ValveCommand, "/hip/valve_command",
                                                  topics.COMMAND_PUBLISHER_QOS)
        stream_until(lambda: diagnostics.any(DRIVER_VALVE, lambda s: s["unexpected_publishers"]
                                             == "/intruder" and s["level"] == 1)
                     and transitions(joined_ns), "the intruder named, the valve safe")
        stream(0.5)  # the controller's commands keep coming: refused
        assert [e["event"] for e in transitions(joined_ns)] == ["safe"], transitions(joined_ns)
        # Refused: the enable bit cleared ("disabled"); a loaded moment without
        # commands can let the Arduino's watchdog say so first.
        assert transitions(joined_ns)[0]["reason"] in ("disabled", "watchdog"), \
            transitions(joined_ns)
        intruder_node.destroy_publisher(intruder)
        intruder = None
        left_ns = time.monotonic_ns()
        stream_until(lambda: any(e["event"] == "active" for e in transitions(left_ns)),
                     "commands forwarded again after the intruder left")
    finally:
        if intruder is not None:
            intruder_node.destroy_publisher(intruder)
        ros_node.destroy_subscription(diagnostics.subscription)
        controller_node.destroy_node()
        intruder_node.destroy_node()
    named = [s for s in diagnostics.seen
             if s["name"] == DRIVER_VALVE and s["unexpected_publishers"] == "/intruder"]
    assert all("every command refused" in s["message"] for s in named), named
    log = processes.output("driver_node")
    assert "unexpected publisher(s) of /hip/valve_command: /intruder" in log, log
    assert "publish(es) this leg's valve command too" in log, log
