"""Hardware in the loop over a pseudo-terminal: emulator + real driver + real controllers.

The Arduino emulator (hipwalk_driver's ``arduino_emulator``: the firmware's
protocol and failsafe, the hipwalk_sim plant behind it) runs on a pty; the
real ``driver_node`` opens it through real serial I/O, and the real
trajectory and force nodes close the loop, exactly as on the rig (no sim
time: the Arduino's clock stamps everything). One graph (module fixture)
serves the tests in order: the gait tracks; then each fault is injected
through the emulator's control socket and the driver must survive it,
report it on /diagnostics with the right level, the valve must reach its
safe state within the watchdog bound when the commands stop, and tracking
must resume.

The emulator runs in **host lockstep** (``--host-lockstep 0.03``, like the
simavr graph test): once the driver speaks, each period that sent a sensor
frame holds the emulator's clock until the command answering it is on the
pty (at most 0.03 s, then counted as a miss). The emulator's clock is the
plant's and the Arduino's ``micros()``, so the loop, the tracking and every
bound are measured on it, whatever the load of this shared 2-core machine;
the timed faults (``stall S``, ``unplug S``) count on it too (S x 1000
periods, never less than S seconds of wall clock, so the driver's
wall-clock stall timeout and reconnection still play out). Asserted: safe
more than the watchdog and at most one period after the last valid command
on the emulator's clock (margin 0), for every safe transition of the
events file. The figures are printed at the end of the module (-s).

``tests/realtime/test_hil_realtime.py`` (``make test-hil``) runs the same
graph tests with the emulator on the wall clock, as the Arduino runs.
"""
from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hipwalk_control.ros import topics
from hipwalk_driver.core.calibration import load_driver_config
from hipwalk_msgs.msg import HipTorque

from graph import Processes, call_until_answered, read_json_lines, wait_until
from source_tree import DRIVER_FILE

#: The emulator's --host-lockstep: each period held at most this long (s of wall clock) for
#: the driver's answer; well below the driver's stall timeout and the controllers' sensor
#: timeout (100 ms, wall clock): a host that does not answer still sees a frame every 30 ms.
HOST_LOCKSTEP_S = 0.03
#: The failsafe bound is asserted on the emulator's own clock (the Arduino's micros(),
#: exact: watchdog < t <= watchdog + one period). With the emulator on the wall clock
#: (tests/realtime) it is a process on a shared machine: measured 47-53 ms there; asserted
#: with this margin only as a check that the emulator kept up with real time.
WALL_MARGIN_MS = 100.0
#: Bounded waits for what advances with the emulator's clock: in lockstep it runs as fast
#: as the host answers, several times slower than real time on a loaded machine.
LOOP_TIMEOUT_S = 240.0
LINK = "arduino_driver: serial link"
VALVE = "arduino_driver: hip valve"


def emulator_args(host_lockstep_s: float) -> list[str]:
    """The emulator's timing arguments: host lockstep (S > 0) or the wall clock (0)."""
    return ["--host-lockstep", f"{host_lockstep_s:g}"] if host_lockstep_s else []


@pytest.fixture(scope="module")
def host_lockstep_s() -> float:
    """The emulator's --host-lockstep S (tests/realtime overrides it: 0, the wall clock)."""
    return HOST_LOCKSTEP_S


class Graph:
    def __init__(self, processes: Processes, ros_node, folder, host_lockstep_s: float) -> None:
        self.lockstep = host_lockstep_s > 0
        self.processes = processes
        self.node = ros_node
        self.link = folder / "arduino"
        self.events_path = folder / "events.jsonl"
        self.control_path = folder / "control.sock"
        self.torque: dict[int, HipTorque] = {}
        self.newest = -1
        self.received = 0
        self.diagnostics: list[tuple[float, dict[str, DiagnosticStatus]]] = []
        self.subscriptions = [
            ros_node.create_subscription(HipTorque, "/hip/torque", self._on_torque,
                                         topics.STATE_QOS),
            ros_node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics,
                                         topics.STATE_QOS)]
        self.measured: dict[str, object] = {}
        self.watchdog_trips: list[dict] = []  # the watchdog transitions the tests checked
        self.commands_stopped: list[tuple[int, int]] = []  # wall_ns windows the tests stopped them

    def _on_torque(self, msg: HipTorque) -> None:
        self.torque[msg.sequence] = msg
        self.newest = max(self.newest, msg.sequence)
        self.received += 1

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.diagnostics.append((time.monotonic(), {s.name: s for s in msg.status}))
        self.received += 1

    def spin(self) -> None:
        # spin_once takes one message: drain what is waiting (1 kHz of torque) each time.
        self.node.spin_once(timeout_sec=0.02)
        for _ in range(500):
            before = self.received
            self.node.spin_once(timeout_sec=0.0)
            if self.received == before:
                break

    def send(self, command: str) -> float:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            sock.sendto(command.encode(), str(self.control_path))
        return time.monotonic_ns()

    def events(self) -> list[dict]:
        return read_json_lines(self.events_path)

    def status_since(self, since: float, name: str = LINK) -> list[DiagnosticStatus]:
        return [d[name] for t, d in self.diagnostics if t >= since and name in d]

    def wait_status(self, since: float, predicate, what: str, timeout_s: float = 10.0,
                    name: str = LINK) -> DiagnosticStatus:
        found: list[DiagnosticStatus] = []

        def check() -> bool:
            found[:] = [s for s in self.status_since(since, name) if predicate(s)]
            return bool(found)

        wait_until(check, timeout_s, self.spin, what)
        return found[0]

    def newest_sequence(self) -> int:
        return self.newest

    def wait_tracking(self, periods: int, timeout_s: float = LOOP_TIMEOUT_S) -> int:
        """Wait for the first torque message newer than what arrived so far, then until
        ``periods`` periods from it have come; returns its sequence.

        From the first new message, not from the newest old one plus one: after a stall
        the sequence jumps by the stalled periods, and a window counted from before the
        jump would lie in the gap (the "streaming" diagnostic can come first).
        """
        start = self.newest_sequence()
        wait_until(lambda: self.newest_sequence() > start, timeout_s, self.spin,
                   "a new controller period")
        first = min(k for k in self.torque if k > start)
        wait_until(lambda: self.newest_sequence() >= first + periods - 1, timeout_s, self.spin,
                   f"{periods} more controller periods")
        return first

    def alive(self) -> None:
        for label, process in self.processes.running:
            assert process.poll() is None, f"{label} exited:\n{self.processes.output(label)}"


def value(status: DiagnosticStatus, key: str) -> str:
    return {kv.key: kv.value for kv in status.values}[key]


def level(status: DiagnosticStatus) -> int:
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


# --- without controllers: two legs, command validation, parameters ------------------------
# (Before the graph's tests: its module-scoped processes, a driver node of the same name
# among them, run from its first test to the end of the module.)

def test_two_legs_publish_what_the_sim_node_publishes_and_bad_commands_never_reach_the_valve(
        processes, ros_node, tmp_path, host_lockstep_s):
    from hipwalk_msgs.msg import HipSensors, ValveCommand
    from sensor_msgs.msg import JointState

    link, events_path = tmp_path / "arduino", tmp_path / "events.jsonl"
    # (Host lockstep: this test process is the controller; each period waits for its command.)
    processes.start("hipwalk_driver", "arduino_emulator", "--legs", "2", "--link", str(link),
                    "--events", str(events_path), *emulator_args(host_lockstep_s))
    received: dict[str, list] = {name: [] for name in ("ls", "rs", "lj", "rj")}
    diagnostics: list[DiagnosticArray] = []
    subs = [ros_node.create_subscription(kind, topic, received[key].append, topics.SENSOR_QOS)
            for key, kind, topic in (("ls", HipSensors, "/left/hip/sensors"),
                                     ("rs", HipSensors, "/right/hip/sensors"),
                                     ("lj", JointState, "/left/joint_states"),
                                     ("rj", JointState, "/right/joint_states"))]
    subs.append(ros_node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append,
                                             topics.STATE_QOS))
    command = ros_node.create_publisher(ValveCommand, "/left/hip/valve_command",
                                        topics.COMMAND_QOS)
    try:
        wait_until(link.is_symlink, 60.0, ros_node.spin_once, "the emulator's pty")
        processes.start("hipwalk_driver", "driver_node", "--ros-args", "-p",
                        "legs:=['left','right']", "-p", f"driver.port:={link}")
        wait_until(lambda: all(len(v) > 20 for v in received.values()), 60.0, ros_node.spin_once,
                   "both legs' sensors and joint states")
        left, right = received["ls"][-1], received["rs"][-1]
        assert (left.header.frame_id, right.header.frame_id) == ("left_hip", "right_hip")
        assert list(received["lj"][-1].name) == ["left_hip", "left_knee"]
        assert list(received["rj"][-1].name) == ["right_hip", "right_knee"]
        # Both legs come from the same frames: same sequences and stamps.
        by_seq = {m.sequence: m.header.stamp for m in received["rs"]}
        common = [m for m in received["ls"] if m.sequence in by_seq]
        assert common and all(by_seq[m.sequence] == m.header.stamp for m in common)
        # At rest (nothing commanded): the piston mid-stroke, theta1 ~ 0, knee on its stop.
        assert 0.02 < left.piston_position_m < 0.08 and abs(received["lj"][-1].position[0]) < 0.05

        def send(current: float, count: int = 1) -> None:
            for _ in range(count):
                newest = received["ls"][-1]
                command.publish(ValveCommand(header=newest.header, sequence=newest.sequence,
                                             valve_current_a=current, enable=True))
                ros_node.spin_once(timeout_sec=0.002)

        def commanding() -> None:  # spin while commanding the left valve (feeds its watchdog)
            send(0.0125)

        def leg0_events(kind: str | None) -> list[dict]:  # None: both kinds, in order
            return [e for e in read_json_lines(events_path)
                    if e["event"] in ((kind,) if kind else ("safe", "active"))
                    and e.get("leg") == 0]

        def leg0_active() -> bool:  # its newest transition (in the file's order) is "active"
            transitions = leg0_events(None)
            return bool(transitions) and transitions[-1]["event"] == "active"

        wait_until(lambda: leg0_events("active"), 10.0, commanding, "left valve commanded")
        send(0.0125)
        sent_ns = time.monotonic_ns()
        send(float("nan"))
        wait_until(lambda: [e for e in leg0_events("safe") if e["wall_ns"] > sent_ns], 10.0,
                   ros_node.spin_once, "left valve safe after a NaN")
        safe = [e for e in leg0_events("safe") if e["wall_ns"] > sent_ns][0]
        assert safe["reason"] == "disabled"  # at once, not by the watchdog
        send(1.0, 20)  # far above 20 mA: clamped

        def counters() -> dict[str, str]:
            for array in reversed(diagnostics):
                for status in array.status:
                    if status.name == LINK:
                        return {kv.key: kv.value for kv in status.values}
            return {}

        # (Command QoS is keep-last 1: a burst may be superseded in part, so >= 1.)
        wait_until(lambda: int(counters().get("commands_invalid", 0)) >= 1
                   and int(counters().get("commands_clamped", 0)) >= 1, 10.0,
                   ros_node.spin_once, "the refused and clamped commands in the diagnostics")
        output = processes.output("driver_node")
        assert "is not finite: not sent" in output and "clamped" in output
        # A watchdog change at run time reaches the Arduino; one above 50 ms is refused.
        assert not set_parameter(ros_node, "driver.watchdog_ms", 80).successful
        wait_until(leg0_active, 10.0, commanding, "left valve commanded")
        changed_ns = time.monotonic_ns()
        assert set_parameter(ros_node, "driver.watchdog_ms", 20).successful
        # Applied on the Arduino, not only sent: a (re)configuration starts safe, so the
        # commanded valve reports "configured" when the new frame arrived there.
        wait_until(lambda: [e for e in leg0_events("safe")
                            if e["reason"] == "configured" and e["wall_ns"] > changed_ns],
                   10.0, commanding, "the new configuration applied on the Arduino")
        wait_until(leg0_active, 10.0, commanding, "left valve commanded again")
        stopped_ns = time.monotonic_ns()
        wait_until(lambda: [e for e in leg0_events("safe") if e["wall_ns"] > stopped_ns],
                   10.0, ros_node.spin_once, "the 20 ms watchdog")
        trip = [e for e in leg0_events("safe") if e["wall_ns"] > stopped_ns][0]
        assert trip["reason"] == "watchdog" and 20.0 < trip["elapsed_ms"] <= 21.0
        assert not [e for e in read_json_lines(events_path)
                    if e.get("leg") == 1 and e["event"] == "active"]  # right never commanded
    finally:
        for sub in subs:
            ros_node.destroy_subscription(sub)
        ros_node.destroy_publisher(command)


def set_parameter(ros_node, name: str, value):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = ros_node.create_client(SetParameters, "/arduino_driver/set_parameters")
    try:
        wait_until(client.service_is_ready, 10.0, ros_node.spin_once, "the parameter service")
        request = SetParameters.Request(parameters=[Parameter(
            name=name, value=ParameterValue(type=ParameterType.PARAMETER_INTEGER,
                                            integer_value=value))])
        # a value set twice is set once: safe to resend
        return call_until_answered(lambda: client.call_async(request), 10.0, ros_node.spin_once,
                                   "the parameter change").results[0]
    finally:
        ros_node.destroy_client(client)


def test_bad_driver_parameters_are_refused_at_start_with_their_reason():
    import subprocess

    from hipwalk_control.ros.install_paths import executable

    cases = (("driver.watchdog_ms:=80", "watchdog_ms must be <= 50"),
             ("driver.baud:=115200", "cannot carry"),
             ("driver.current_min_a:=0.013", "safe state"))
    started = [subprocess.Popen([str(executable("hipwalk_driver", "driver_node")), "--ros-args",
                                 "-p", param], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True) for param, _ in cases]
    try:
        for (param, words), process in zip(cases, started):
            stdout, stderr = process.communicate(timeout=60)
            assert process.returncode == 2, (param, stdout, stderr)
            lines = [line for line in stderr.splitlines() if line.strip()]
            assert len(lines) == 1 and words in lines[0], (param, stderr)
    finally:
        for process in started:
            if process.poll() is None:
                process.kill()
                process.wait(timeout=5)


def test_bringup_support_builds_the_driver_command_line():
    from hipwalk_driver.ros.bringup_support import driver_command, emulator_command

    command = driver_command("/tmp/hipwalk_arduino", ["left", "right"],
                             ["--params-file", "/x.yaml"], duration_s=5)
    assert command[0].endswith("lib/hipwalk_driver/driver_node")
    assert command[1:4] == ["--ros-args", "--params-file", "/x.yaml"]
    assert "legs:=['left','right']" in command and "driver.port:=/tmp/hipwalk_arduino" in command
    assert "duration_s:=5.0" in command
    emulator = emulator_command("/tmp/a", 2, events="/tmp/e.jsonl", host_lockstep_s=0.03)
    assert emulator[0].endswith("lib/hipwalk_driver/arduino_emulator")
    assert emulator[1:] == ["--legs", "2", "--link", "/tmp/a", "--host-lockstep", "0.03",
                            "--events", "/tmp/e.jsonl"]
    assert "--host-lockstep" not in emulator_command("/tmp/a", 1)


# --- the graph: gait and faults ---------------------------------------------------------

@pytest.fixture(scope="module")
def graph(ros_node, tmp_path_factory, host_lockstep_s):
    folder = tmp_path_factory.mktemp("hil")
    processes = Processes(folder)
    g = Graph(processes, ros_node, folder, host_lockstep_s)
    try:
        # As `bringup --hardware` runs them: rclpy's EventsExecutor on the wall clock.
        events = ["-p", "runtime.executor:=events"]
        processes.start("hipwalk_driver", "arduino_emulator", "--link", str(g.link),
                        "--events", str(g.events_path), "--control", str(g.control_path),
                        *emulator_args(host_lockstep_s))
        processes.start("hipwalk_control", "trajectory_node", "--ros-args", *events)
        processes.start("hipwalk_control", "force_node", "--ros-args", *events)
        wait_until(lambda: g.link.is_symlink() and g.control_path.exists()
                   and g.subscriptions[0].get_publisher_count() > 0, 60.0, g.spin,
                   "the emulator's pty and the controllers")
        processes.start("hipwalk_driver", "driver_node", "--ros-args",
                        "-p", f"driver.port:={g.link}", *events)
        # Commands flow once DDS discovery has matched driver and force node.
        wait_until(lambda: any(e["event"] == "active" for e in g.events()), 60.0, g.spin,
                   "the first valve command at the emulator")
        g.first_command_sequence = min(e["t_us"] for e in g.events()
                                       if e["event"] == "active") // 1000
        g.wait_tracking(500)
        yield g
    finally:
        for sub in g.subscriptions:
            ros_node.destroy_subscription(sub)
        processes.stop_all()
        summary = [line for line in processes.output("arduino_emulator").splitlines()
                   if "stopped after" in line]
        if summary:
            g.measured["emulator"] = summary[-1]
        if g.measured:
            print(f"\nHIL measurements ({'host lockstep' if g.lockstep else 'wall clock'}):",
                  json.dumps(g.measured, indent=1))


def tracking(graph: Graph, first: int, last: int) -> tuple[float, float, float]:
    msgs = [graph.torque[k] for k in range(first, last + 1) if k in graph.torque]
    errors = np.array([m.theta1_error_rad for m in msgs])
    desired = np.array([m.theta1_desired_rad for m in msgs])
    return float(np.sqrt(np.mean(errors ** 2))), float(np.max(np.abs(desired))), \
        len(msgs) / (last - first + 1)


#: Tracking RMS theta1 error limits (rad), by host lockstep (True) or wall clock (False).
#: Untracked, the RMS error would be the gait's own RMS, 0.3/sqrt(2) = 0.21 rad. In host
#: lockstep the loop closes every period whatever the load (measured 0.0059-0.0069 rad,
#: quiet and with two busy loops running; docs/PROTOCOL.md); on the wall clock the realtime
#: sim node measures 0.01-0.045 rad here depending on its load and the HIL loop adds the
#: serial hop and the driver, hence the slack.
RMS_LIMIT_RAD = {True: 0.02, False: 0.06}
#: After a fault is cleared: the leg back on the gait within this (rad), measured over the
#: second half of the 1000 periods waited (lockstep: 0.004-0.016 rad measured, the highest
#: after the unplug, whose reconnection restarts the controllers' estimators).
RESUMED_RMS_LIMIT_RAD = {True: 0.04, False: 0.08}


def check_tracking_resumes(graph: Graph, label: str, periods: int = 1000) -> None:
    """``periods`` more controller periods come, and over their second half the leg tracks."""
    first = graph.wait_tracking(periods)
    rms, amplitude, _ = tracking(graph, first + periods // 2, first + periods - 1)
    graph.measured[f"{label}_tracking_rms_after_rad"] = round(rms, 5)
    assert amplitude > 0.05 and rms < RESUMED_RMS_LIMIT_RAD[graph.lockstep], rms


def test_gait_tracks_through_the_driver_and_real_serial_io(graph):
    # Sample k has sequence k (emulator clock from 0, no reset). The gait clock starts at
    # the first sample, the valve only once DDS discovery has matched the force node, so
    # the leg first has to catch up: settle 1.5 s after the first command, then 2 s (one
    # gait period) of tracking.
    start = graph.first_command_sequence + 1500
    wait_until(lambda: graph.newest_sequence() >= start + 2000, LOOP_TIMEOUT_S, graph.spin,
               "3.5 s of tracking")
    rms, amplitude, answered = tracking(graph, start, start + 2000)
    graph.measured["tracking_rms_rad"] = round(rms, 5)
    graph.measured["torque_received_share"] = round(answered, 3)
    assert amplitude > 0.25  # the gait really moves (theta1d peaks at 0.3 rad)
    # Enough of the period heard for the RMS to mean something (the share of torque
    # messages this test process receives depends on the machine's load).
    window = [k for k in range(start, start + 2001) if k in graph.torque]
    assert len(window) > 200 and window[-1] - window[0] > 1500
    assert rms < RMS_LIMIT_RAD[graph.lockstep]
    assert not [e for e in graph.events() if e["event"] in ("plant_failure", "error")]
    # Driver healthy: streaming, no corruption; late frames may warn on a loaded machine
    # (and in lockstep, where the emulator's clock falls behind the wall clock), and so
    # may a stall: a host process starved for 0.1 s reports one (the driver's stall timeout
    # is on the host's wall clock), so the report looked at is a streaming one.
    status = graph.wait_status(time.monotonic(), lambda s: value(s, "state") == "streaming",
                               "diagnostics while streaming")
    assert level(status) in (DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0]), status.message
    assert value(status, "crc_failures") == "0"
    valve = graph.status_since(0.0, VALVE)[-1]
    assert valve.message == "commanded" and level(valve) == DiagnosticStatus.OK[0]
    graph.alive()


def no_watchdog_trip_since(graph: Graph, since_ns: int) -> None:
    """In lockstep a fault that leaves frames to answer never stops the commands for a
    watchdog period (50 periods unanswered). (The controllers may still command the valve
    safe, "disabled", on their wall-clock sensor timeout when the loaded host itself
    stalls for 0.1 s: that is theirs, counted as controller_safe_commands.)"""
    if graph.lockstep:
        assert not [e for e in graph.events() if e["event"] == "safe"
                    and e["reason"] == "watchdog" and e["wall_ns"] >= since_ns]


def test_corrupted_bytes_are_counted_and_reported_and_the_loop_goes_on(graph):
    before = graph.wait_status(time.monotonic(), lambda s: True, "diagnostics")
    crc_before = int(value(before, "crc_failures"))
    since, since_ns = time.monotonic(), time.monotonic_ns()
    graph.send("corrupt 0.05")
    warn = graph.wait_status(since, lambda s: level(s) == DiagnosticStatus.WARN[0]
                             and "CRC failure" in s.message, "a CRC WARN")
    time.sleep(0.5)  # keep corrupting while diagnostics are published
    graph.send("clear")
    after = graph.wait_status(time.monotonic(), lambda s: True, "diagnostics")
    graph.measured["crc_failures_under_corruption"] = int(value(after, "crc_failures")) - crc_before
    graph.measured["framing_errors_under_corruption"] = int(value(after, "framing_errors"))
    assert int(value(after, "crc_failures")) > crc_before
    assert value(after, "disconnects") == value(before, "disconnects")  # no reconnect needed
    assert warn.message
    check_tracking_resumes(graph, "corrupt")
    no_watchdog_trip_since(graph, since_ns)  # a frame lost here and there: no watchdog trip
    graph.alive()


def test_dropped_frames_are_reported_as_lost(graph):
    since, since_ns = time.monotonic(), time.monotonic_ns()
    graph.send("drop 0.05")
    warn = graph.wait_status(since, lambda s: level(s) == DiagnosticStatus.WARN[0]
                             and "lost" in s.message, "a lost-frames WARN")
    graph.send("clear")
    graph.measured["frames_lost_reported"] = int(value(warn, "window_frames_lost"))
    assert int(value(warn, "frames_lost")) > 0
    check_tracking_resumes(graph, "drop")
    no_watchdog_trip_since(graph, since_ns)
    graph.alive()


def safe_event_after(graph: Graph, since_ns: int, what: str) -> dict:
    found: list[dict] = []

    def check() -> bool:
        found[:] = [e for e in graph.events() if e["event"] == "safe" and e["wall_ns"] >= since_ns]
        return bool(found)

    wait_until(check, 10.0, graph.spin, what)
    return found[0]


def check_safe_bound(event: dict, label: str, graph: Graph, controllers_may_precede: bool = False
                     ) -> None:
    """The first safe transition after the commands stopped: the Arduino's watchdog, in
    (watchdog, watchdog + one period] after the last valid command on the emulator's clock.

    ``controllers_may_precede``: the port stays open, so the controllers' safe command (their
    sensor timeout, 0.1 s on the host's wall clock) can reach the Arduino; it comes first
    only if the emulator ran at less than half real time meanwhile (never seen). That is
    safe earlier, still within the bound, and recorded as such."""
    watchdog_ms = load_driver_config(DRIVER_FILE).watchdog_ms
    period_ms = 1.0
    graph.measured[f"{label}_safe_after_last_command_ms"] = round(event["elapsed_ms"], 3)
    graph.measured[f"{label}_safe_after_last_command_wall_ms"] = round(event["elapsed_wall_ms"], 3)
    graph.measured[f"{label}_safe_reason"] = event["reason"]
    if controllers_may_precede and event["reason"] == "disabled":
        assert event["elapsed_ms"] <= watchdog_ms + period_ms
        return
    graph.watchdog_trips.append(event)
    assert event["reason"] == "watchdog"
    assert watchdog_ms < event["elapsed_ms"] <= watchdog_ms + period_ms
    if not graph.lockstep:  # in lockstep the wall clock is the host's, not the Arduino's
        assert event["elapsed_wall_ms"] <= watchdog_ms + period_ms + WALL_MARGIN_MS


def test_a_stalled_stream_is_an_error_and_the_valve_goes_safe_within_the_bound(graph):
    since = time.monotonic()
    sent_ns = graph.send("stall 1.5")  # (1.5 s of the emulator's clock in lockstep)
    error = graph.wait_status(since, lambda s: level(s) == DiagnosticStatus.ERROR[0],
                              "an ERROR for the stall")
    assert "stalled" in error.message
    # No samples -> no commands -> the Arduino's watchdog centres the spool.
    check_safe_bound(safe_event_after(graph, sent_ns, "the valve safe"), "stall", graph,
                     controllers_may_precede=True)
    # The valve's state is unknown while stalled: ERROR too.
    graph.wait_status(since, lambda s: level(s) == DiagnosticStatus.ERROR[0], "valve ERROR",
                      name=VALVE)
    # The stream comes back by itself; the controllers take over again.
    graph.wait_status(time.monotonic(), lambda s: value(s, "state") == "streaming",
                      "streaming again")
    graph.commands_stopped.append((sent_ns, time.monotonic_ns()))
    check_tracking_resumes(graph, "stall")
    assert any(e["event"] == "active" and e["wall_ns"] > sent_ns for e in graph.events())
    graph.wait_status(time.monotonic(), lambda s: level(s) == DiagnosticStatus.OK[0]
                      and s.message == "commanded", "valve OK, commanded", name=VALVE)
    graph.alive()


def test_an_unplugged_port_is_an_error_retried_and_resumed_without_a_restart(graph):
    last_before = graph.newest_sequence()
    since = time.monotonic()
    sent_ns = graph.send("unplug 1.5")
    error = graph.wait_status(since, lambda s: level(s) == DiagnosticStatus.ERROR[0]
                              and "not open" in s.message, "an ERROR for the unplugged port")
    check_safe_bound(safe_event_after(graph, sent_ns, "the valve safe"), "unplug", graph)
    back = graph.wait_status(since, lambda s: value(s, "state") == "streaming"
                             and int(value(s, "reconnects")) >= 1, "reconnected", timeout_s=20.0)
    graph.measured["reconnects"] = int(value(back, "reconnects"))
    graph.commands_stopped.append((sent_ns, time.monotonic_ns()))
    first = graph.wait_tracking(1)
    assert first > last_before  # the sequence continues
    check_tracking_resumes(graph, "unplug")
    assert any(e["event"] == "active" and e["wall_ns"] > sent_ns for e in graph.events())
    assert "lost" in graph.processes.output("driver_node") and error.message
    graph.alive()


def test_deactivating_the_driver_makes_the_valve_safe_at_once(graph):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    client = graph.node.create_client(ChangeState, "/arduino_driver/change_state")
    try:
        wait_until(lambda: client.service_is_ready(), 10.0, graph.spin, "the lifecycle service")

        def change(transition: int) -> bool:
            future = client.call_async(ChangeState.Request(transition=Transition(id=transition)))
            wait_until(future.done, 10.0, graph.spin, "the transition")
            return future.result().success

        # A transition is not safe to resend; a refused one is (configure, while
        # active): once it is answered, so are this client's next requests.
        refused = call_until_answered(lambda: client.call_async(ChangeState.Request(
            transition=Transition(id=Transition.TRANSITION_CONFIGURE))), 30.0, graph.spin,
            "the lifecycle service")
        assert not refused.success
        sent_ns = time.monotonic_ns()
        assert change(Transition.TRANSITION_DEACTIVATE)
        event = safe_event_after(graph, sent_ns, "the valve safe on deactivate")
        # Cleared enable bits, not the watchdog: before the watchdog would have tripped
        # (emulator clock; the wall figure includes the service round trip).
        assert event["reason"] == "disabled"
        assert event["elapsed_ms"] < load_driver_config(DRIVER_FILE).watchdog_ms
        graph.measured["deactivate_safe_after_last_command_ms"] = round(event["elapsed_ms"], 3)
        graph.measured["deactivate_request_to_safe_wall_ms"] = round(
            (event["wall_ns"] - sent_ns) * 1e-6, 3)
        graph.wait_status(time.monotonic(), lambda s: level(s) == DiagnosticStatus.OK[0]
                          and "inactive" in s.message, "valve safe while inactive", name=VALVE)
        assert change(Transition.TRANSITION_ACTIVATE)
        check_tracking_resumes(graph, "reactivate")
    finally:
        graph.node.destroy_client(client)
    graph.alive()


def test_every_safe_transition_of_the_run_is_explained_and_within_the_bound(graph):
    """The events file: each watchdog transition in (watchdog, watchdog + one period]."""
    watchdog_ms = load_driver_config(DRIVER_FILE).watchdog_ms
    safe = [e for e in graph.events() if e["event"] == "safe"]
    trips = [e for e in safe if e["reason"] == "watchdog"]
    graph.measured["watchdog_trips_ms"] = [round(e["elapsed_ms"], 3) for e in trips]
    graph.measured["controller_safe_commands"] = len([e for e in safe if e["reason"] == "disabled"])
    graph.measured["host_missed_periods"] = len([e for e in graph.events()
                                                 if e["event"] == "host_missed"])
    assert all(watchdog_ms < e["elapsed_ms"] <= watchdog_ms + 1.0 for e in trips), trips
    assert {e["reason"] for e in safe} <= {"watchdog", "disabled", "configured"}
    assert all(e in trips for e in graph.watchdog_trips)
    if graph.lockstep:
        # The commands stopped only where the tests stopped them (stall, unplug): the
        # loaded host never let the valve go uncommanded for a watchdog period.
        assert all(any(start <= e["wall_ns"] <= end for start, end in graph.commands_stopped)
                   for e in trips), (trips, graph.commands_stopped)
