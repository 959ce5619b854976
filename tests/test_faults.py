"""Fault injection: bad commands, e-stop, sensor loss, NaN in each stage, killed controllers.

Lockstep where the property does not need the wall clock (the sim alone,
this test answering its samples); realtime only where it does (a killed
controller, a stalled sensor stream). Times to the safe state are measured
from the sim's own event stamps (``events_file``) and printed; the one bound
asserted is on the sim's clock (the watchdog: safe more than
``driver.watchdog_ms`` and at most one period after the last valid command).
"""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import Trigger

from hipwalk_control.ros import topics
from hipwalk_control.ros.realtime import POLLER_NAME, cpuidle_driver
from hipwalk_control.core.config import driver_section, load_config
from source_tree import CONFIG_DIR
from hipwalk_msgs.msg import ForceState, HipSensors, HipTorque, ValveCommand

from graph import Recorder, call_until_answered, drain, python_program, read_json_lines, wait_until

CONFIG = load_config(CONFIG_DIR)
CENTRE_A = CONFIG.actuator.valve_current_center_a
WATCHDOG_MS = float(driver_section(CONFIG_DIR)["watchdog_ms"])
PERIOD_MS = CONFIG.control.period_s * 1e3
# A hip torque the force controller is asked for that its F_d limit (limits.force_n)
# clips and the valve cannot follow (the force node itself does not clip torque).
STEP_TORQUE_NM = 2.0 * CONFIG.limits.hip_torque_nm
#: bringup's SCHED_FIFO priority of a run on the wall clock (gains.yaml), where permitted.
RT_PRIORITY = CONFIG.control.realtime_priority


def read_events(path) -> list[dict]:
    return read_json_lines(path)


def call(ros_node, name: str) -> Trigger.Response:
    client = ros_node.create_client(Trigger, name)
    try:
        assert client.wait_for_service(timeout_sec=60.0), name
        # e-stop and reset: latched or cleared once, whether asked once or twice
        return call_until_answered(lambda: client.call_async(Trigger.Request()), 30.0,
                                   ros_node.spin_once, name)
    finally:
        ros_node.destroy_client(client)


def test_sim_refuses_bad_commands_and_latches_the_estop(processes, ros_node, tmp_path):
    """Lockstep, this test as the controller: NaN, far out of range, e-stop, reset."""
    events_path = tmp_path / "events.jsonl"
    plan = {5: float("nan"), 10: 1.0e3}  # sample -> valve current sent (A)
    received: list[HipSensors] = []
    diagnostics: list[dict] = []
    state = {"answering": True}
    commands = ros_node.create_publisher(ValveCommand, "/hip/valve_command", topics.COMMAND_QOS)

    def answer(sample: HipSensors) -> None:
        received.append(sample)
        if state["answering"]:
            commands.publish(ValveCommand(header=sample.header, sequence=sample.sequence,
                                          valve_current_a=plan.get(sample.sequence, CENTRE_A),
                                          enable=True))

    def on_diagnostics(msg: DiagnosticArray) -> None:
        diagnostics.extend({"name": s.name, "level": s.level[0], "message": s.message,
                            **{v.key: v.value for v in s.values}} for s in msg.status)

    subscriptions = [
        ros_node.create_subscription(HipSensors, "/hip/sensors", answer, topics.SENSOR_QOS),
        ros_node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics,
                                     topics.STATE_QOS)]
    try:
        sim = processes.start("hipwalk_sim", "sim_node", "--ros-args",
                              "-p", f"events_file:={events_path}")
        wait_until(lambda: len(received) > 30, 60.0, ros_node.spin_once, "30 samples")
        assert call(ros_node, "/sim/estop").success
        estop_at = max(s.sequence for s in received)
        wait_until(lambda: max(s.sequence for s in received) > estop_at + 20, 30.0,
                   ros_node.spin_once, "20 samples under the e-stop")
        wait_until(lambda: any(d["state"] == "estop" for d in diagnostics), 10.0,
                   ros_node.spin_once, "the e-stop on /diagnostics")
        assert call(ros_node, "/sim/reset").success
        reset_at = max(s.sequence for s in received)
        reported = len(diagnostics)
        wait_until(lambda: max(s.sequence for s in received) > reset_at + 20, 30.0,
                   ros_node.spin_once, "20 samples after the reset")
        assert not call(ros_node, "/sim/reset").success  # nothing latched any more
        # Diagnostics come at their own rate (not per sample): wait for the one after
        # the reset, while this test keeps answering.
        wait_until(lambda: any(d["name"] == "sim: hip valve" and d["state"] == "commanded"
                               for d in diagnostics[reported:]), 10.0, ros_node.spin_once,
                   "the valve commanded again on /diagnostics")
    finally:
        for subscription in subscriptions:
            ros_node.destroy_subscription(subscription)
        ros_node.destroy_publisher(commands)
    processes.stop(sim)
    events = read_events(events_path)
    by_k = [(e["k"], e["event"], e["reason"]) for e in events]
    # NaN at sample 5: that period safe, the next command valid again.
    assert (5, "safe", "non-finite") in by_k and (6, "active", "commanded") in by_k, by_k
    # 1000 A is a valid number: applied, clamped to driver.current_max_a (no event, no
    # failure), and the valve's diagnostics say so with the count.
    assert not [e for e in events if e["k"] == 10]
    assert any(d["name"] == "sim: hip valve" and d["level"] >= 1 and d["clamped"] == "1"
               and "1 command(s) outside" in d["message"] for d in diagnostics), diagnostics
    assert "plant failure" not in processes.output("sim_node")
    assert "is not finite: refused" in processes.output("sim_node")
    # The e-stop held the valve safe while commands kept coming, until the reset.
    estop = [e for e in events if e["reason"] == "estop"]
    assert len(estop) == 1
    after = [e for e in events if e["k"] > estop[0]["k"]]
    assert after[0]["reason"] == "idle" and after[0]["k"] >= estop[0]["k"] + 20, after
    assert after[1]["event"] == "active", after
    levels = {d["state"]: d["level"] for d in diagnostics if d["name"] == "sim: hip valve"}
    assert levels["estop"] == 2 and levels["commanded"] == 0, levels


def test_controllers_hold_the_valve_safe_on_nan_and_sensor_loss(processes, ros_node):
    """Wall clock (the loss is a time): this test publishes samples and torques."""
    commands: list[ValveCommand] = []
    arrived_ns: list[int] = []
    traj_torque = Recorder(ros_node, HipTorque, "/traj/torque")
    force_state = Recorder(ros_node, ForceState, "/hip/force")
    sensors = ros_node.create_publisher(HipSensors, "/hip/sensors", topics.SENSOR_QOS)
    torques = ros_node.create_publisher(HipTorque, "/hip/torque", topics.COMMAND_QOS)
    def on_command(msg: ValveCommand) -> None:
        commands.append(msg)
        arrived_ns.append(time.monotonic_ns())

    # Every command, as the force node keeps them (keep last 1000): with depth 1 a loss's
    # safe command replaced the answer to the NaN torque before this probe took it, and
    # that sample was never answered again (seen under load).
    valve = ros_node.create_subscription(ValveCommand, "/hip/valve_command", on_command,
                                         topics.COMMAND_PUBLISHER_QOS)
    processes.start("hipwalk_control", "force_node")
    # The trajectory node's output goes elsewhere: this test is the torque source.
    processes.start("hipwalk_control", "trajectory_node", "--ros-args", "-r",
                    "hip/torque:=/traj/torque")
    wait_until(lambda: sensors.get_subscription_count() >= 2
               and valve.get_publisher_count() > 0
               and traj_torque.subscription.get_publisher_count() > 0, 60.0,
               ros_node.spin_once, "both controllers")
    x_m = CONFIG.actuator.stroke_m / 2
    sequence = [0]
    t0_ns = time.time_ns()

    def publish(n: int, nan_sensor: int = -1, nan_torque: int = -1, step_at: int = -1,
                paced: bool = False) -> None:
        """``paced``: each sample sent (again) until answered before the next, so that
        the force node sees every one however loaded the machine (its time is the stamps)."""
        for _ in range(n):
            k = sequence[0]
            sequence[0] += 1
            sample = HipSensors(sequence=k, chamber_1_pressure_pa=3.0e5,
                                chamber_2_pressure_pa=3.0e5, piston_position_m=x_m,
                                knee_angle_rad=0.0)
            stamp = t0_ns + k * 1_000_000
            sample.header.stamp.sec, sample.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            if k == nan_sensor:
                sample.chamber_1_pressure_pa = float("nan")
            torque_nm = STEP_TORQUE_NM if 0 <= step_at <= k else 0.1
            torque = HipTorque(header=sample.header, sequence=k,
                               hip_torque_nm=float("nan") if k == nan_torque else torque_nm)
            sensors.publish(sample)
            torques.publish(torque)
            ros_node.spin_once(timeout_sec=0.0)
            time.sleep(0.001)
            # Samples are best effort (one may be lost): send an injected one until
            # answered, and a NaN sample until the trajectory node has seen it too (a
            # busy moment can cost it samples the force node gets).
            deadline = time.monotonic() + 30.0
            while (paced or k in (nan_sensor, nan_torque)) and (
                    answered(k) is None or (k == nan_sensor and f"unusable sensor sample {k} "
                                            not in processes.output("trajectory_node"))):
                assert time.monotonic() < deadline, f"sample {k} never answered"
                sensors.publish(sample)
                ros_node.spin_once(timeout_sec=0.02)

    def answered(k: int) -> ValveCommand | None:
        return next((c for c in commands if c.sequence == k), None)

    publish(300, nan_sensor=150, nan_torque=200)
    stall_ns = time.monotonic_ns()  # the last sample was just sent
    wait_until(lambda: answered(299) is not None, 30.0, ros_node.spin_once, "sample 299 answered")
    assert answered(150).enable is False and answered(200).enable is False
    answers: dict[int, ValveCommand] = {}
    for c in list(commands):
        answers.setdefault(c.sequence, c)
    assert all(c.enable for k, c in answers.items() if k not in (150, 200))
    assert len(answers) > 10  # the force law answered (best effort: not every sample)
    assert all(np.isfinite(c.valve_current_a) for c in commands)
    # The injected samples were sent until answered (and seen): answered again each
    # time. A loaded moment can starve the force node past control.sensor_timeout_s:
    # it then commands the safe state again under the newest sample's number, and
    # says so. Nothing else repeats a number.
    repeats = [c for c in commands if c is not answers[c.sequence]
               and c.sequence not in (150, 200, 299)]
    assert all(not c.enable for c in repeats)
    assert len(repeats) <= processes.output("force_node").count("sensor loss")
    # Stall: the force node commands the safe state, once, and says so once.
    wait_until(lambda: any(c.sequence == 299 and not c.enable for c in commands), 10.0,
               ros_node.spin_once, "the safe command on sensor loss")
    drain(ros_node, lambda: len(commands))  # whatever else came, taken
    assert [c.enable for c in commands if c.sequence == 299] == [True, False]
    assert commands[-1].sequence == 299  # nothing after it while no sample comes
    print(f"\nsensor stall: the force node's safe command arrived "
          f"{(arrived_ns[-1] - stall_ns) * 1e-6:.0f} ms (wall) after the last sample "
          f"(control.sensor_timeout_s = {CONFIG.control.sensor_timeout_s:g} s)")
    # Restored: commanding again (a stamp gap of the stall: the estimators restart).
    # From sample 1150 on, a torque step the valve cannot follow: it opens fully,
    # and the force state says so. The valve saturates for 20 samples after the
    # step (1151-1170 offline: F_d' of the clipped step); paced, so that no lost sample hides them
    # (under load the force node once paired none of them).
    sequence[0] = 1001
    publish(200, step_at=1150, paced=True)
    wait_until(lambda: answered(1200) is not None, 30.0, ros_node.spin_once, "sample 1200 answered")
    assert answered(1200).enable
    wait_until(lambda: max(force_state.messages, default=0) >= 1200, 30.0, ros_node.spin_once,
               "the force state of sample 1200")
    spool_max_m = CONFIG.actuator.spool_max_m
    for k, state in force_state.messages.items():
        command = answered(k)
        if command is not None and command.enable:
            assert state.valve_saturated == (abs(command.spool_position_m) == spool_max_m), k
    before = [m.valve_saturated for k, m in force_state.messages.items() if 1100 <= k < 1150]
    after = [m.valve_saturated for k, m in force_state.messages.items() if 1150 <= k <= 1200]
    assert before and not any(before) and any(after)
    assert all(m.force_saturated for k, m in force_state.messages.items() if k >= 1150)
    wait_until(lambda: max(traj_torque.messages, default=0) >= 1200, 30.0, ros_node.spin_once,
               "the trajectory node tracking again")
    assert all(np.isfinite(m.hip_torque_nm) for m in traj_torque.messages.values())

    def ends_in_loss(log: str) -> bool:
        return log.rfind("sensor loss") > log.rfind("sensor samples back")

    # This probe's samples have ended too: a loss that each node reports as well.
    wait_until(lambda: all(ends_in_loss(processes.output(name))
                           for name in ("force_node", "trajectory_node")),
               10.0, ros_node.spin_once, "both nodes to report the end of the samples")
    force_log = processes.output("force_node")
    traj_log = processes.output("trajectory_node")
    assert "chamber_1_pressure_pa = nan" in force_log and "chamber_1_pressure_pa = nan" in traj_log
    assert "non-finite hip torque nan for sample 200" in force_log
    for log in (force_log, traj_log):
        # Said once per loss (the stall, the end; a loaded machine may add one), and
        # once when it ended.
        assert log.count("sensor loss") == log.count("sensor samples back") + 1 >= 2, log
    # A bad value at run time is refused, the node keeps running.
    client = AsyncParameterClient(ros_node, "force_controller")
    assert client.wait_for_services(timeout_sec=30.0)
    for name, value in (("limits.force_n", float("nan")), ("control.sensor_timeout_s", -1.0)):
        result = call_until_answered(lambda name=name, value=value:
                                     client.set_parameters([Parameter(name, value=value)]),
                                     30.0, ros_node.spin_once, f"set {name}")  # refused: resendable
        assert not result.results[0].successful, name
    for entity in (sensors, torques):
        ros_node.destroy_publisher(entity)
    ros_node.destroy_subscription(valve)
    ros_node.destroy_subscription(traj_torque.subscription)
    ros_node.destroy_subscription(force_state.subscription)


def _tagged(processes, label: str):
    return next(p for name, p in processes.running if name == label)


def test_killed_controller_makes_the_valve_safe_within_the_watchdog(processes, ros_node,
                                                                    tmp_path):
    """Realtime (the watchdog is a time): kill -9 each controller; restart it; commands resume.

    Tracking after a restart is judged in lockstep (next test): realtime
    tracking depends on the machine's load.
    """
    events_path = tmp_path / "events.jsonl"
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    processes.start("hipwalk_control", "trajectory_node", label="trajectory_node")
    processes.start("hipwalk_control", "force_node", label="force_node")
    wait_until(lambda: torque.subscription.get_publisher_count() > 0, 60.0, ros_node.spin_once,
               "trajectory_node")
    processes.start("hipwalk_sim", "sim_node", "--ros-args", "-p", "timing_mode:=realtime",
                    "-p", "min_sensor_subscribers:=2", "-p", f"events_file:={events_path}")
    figures = []
    for victim in ("force_node", "trajectory_node"):
        newest = max(torque.messages, default=0)
        wait_until(lambda newest=newest: max(torque.messages, default=0) > newest + 500, 120.0,
                   ros_node.spin_once, f"the loop running before killing {victim}")
        wait_until(lambda: (read_events(events_path) or [{}])[-1].get("event") == "active", 30.0,
                   ros_node.spin_once, "the valve commanded")
        process = _tagged(processes, victim)
        kill_ns = time.monotonic_ns()
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10.0)
        # Safe, and it stays safe: nothing commands it any more.
        wait_until(lambda: read_events(events_path)[-1]["event"] != "active", 10.0,
                   ros_node.spin_once, f"the valve safe after killing {victim}")
        ros_node.spin_once(timeout_sec=0.5)
        events = read_events(events_path)
        last_active = max(i for i, e in enumerate(events) if e["event"] == "active")
        assert last_active < len(events) - 1, events  # it stays safe
        event = events[last_active + 1]  # what made it safe (later ones only say why it stays)
        assert event["event"] == "safe" and event["reason"] in ("watchdog", "disabled"), events
        if event["reason"] == "watchdog":
            # On the sim's clock: more than the watchdog, at most one period more.
            assert WATCHDOG_MS < event["elapsed_ms"] <= WATCHDOG_MS + PERIOD_MS + 1e-9, event
        figures.append(f"kill -9 {victim}: safe ({event['reason']}) "
                       f"{(event['monotonic_ns'] - kill_ns) * 1e-6:.1f} ms (wall) after the kill, "
                       f"{event['elapsed_ms']:.1f} ms (sim clock) after the last valid command")
        # Restart that controller only: the sim and the other controller run on.
        processes.running.remove((victim, process))
        restart_ns = time.monotonic_ns()
        processes.start("hipwalk_control", victim, label=victim)
        # Each node says what it has received while it waits: kept in a failure.
        wait_until(lambda restart_ns=restart_ns: any(
                       e["event"] == "active" and e["monotonic_ns"] > restart_ns
                       for e in read_events(events_path)), 120.0,
                   ros_node.spin_once, f"commands again from the restarted {victim}",
                   lambda: processes.tails("force_node", "trajectory_node", "sim_node"))
    ros_node.destroy_subscription(torque.subscription)
    print("\n" + "\n".join(figures))


def test_restarted_controller_restores_tracking_without_restarting_the_rest(processes,
                                                                            ros_node):
    """Lockstep: the sim waits (re-sending) while a controller is dead; a new one takes over."""
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    processes.start("hipwalk_control", "trajectory_node", label="trajectory_node")
    processes.start("hipwalk_control", "force_node", label="force_node")
    wait_until(lambda: torque.subscription.get_publisher_count() > 0, 60.0, ros_node.spin_once,
               "trajectory_node")
    sim = processes.start("hipwalk_sim", "sim_node", "--ros-args", "-p", "lockstep_timeout_s:=0.2",
                          "-p", "min_sensor_subscribers:=2", "-p", "duration_s:=4.5")
    for victim, at in (("force_node", 800), ("trajectory_node", 1500)):
        wait_until(lambda at=at: max(torque.messages, default=0) >= at, 120.0, ros_node.spin_once,
                   f"sample {at}")
        process = _tagged(processes, victim)
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10.0)
        processes.running.remove((victim, process))
        processes.start("hipwalk_control", victim, label=victim)
    wait_until(lambda: sim.poll() is not None, 240.0, ros_node.spin_once, "the sim to finish")
    assert sim.returncode == 0, processes.output("sim_node")
    wait_until(lambda: max(torque.messages) >= 4499, 10.0, ros_node.spin_once, "the last torque")
    ros_node.destroy_subscription(torque.subscription)
    # The restarted trajectory node starts its gait at its first sample: judge the
    # last 1.5 s, after it settled (lockstep tracks the average walk to < 0.01 rad RMS).
    late = np.array([m.theta1_error_rad for k, m in torque.messages.items() if k >= 3000])
    assert late.size > 1000
    assert np.sqrt(np.mean(late ** 2)) < 0.02, np.sqrt(np.mean(late ** 2))
    assert "sending the sample again" in processes.output("sim_node")


def test_sigkill_of_the_whole_graph_leaves_a_bag_readable_up_to_its_last_chunk(processes,
                                                                              ros_node, tmp_path):
    """kill -9 of bringup, sim, controllers and recorder: every chunk on disk reads back.

    Realtime (the wall clock fills chunks fast). The writer holds the open chunk
    in memory and writes it whole when it closes (at 1 MiB or 0.5 s,
    bag_writer.CHUNK_PERIOD_S), so what SIGKILL loses is that chunk and the
    writer's queue: a bounded tail.
    """
    from hipwalk_bringup.ros import bag_reader

    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    bringup = processes.start("hipwalk_bringup", "bringup", "--quiet", "--timing", "realtime",
                              "--record", str(tmp_path), "--bag-name", "killed")
    mcap_files = lambda: list((tmp_path / "killed").glob("*.mcap"))  # noqa: E731
    wait_until(lambda: bringup.poll() is not None
               or (mcap_files() and mcap_files()[0].stat().st_size > 2 * 2 ** 20), 180.0,
               ros_node.spin_once, "two chunks written", lambda: processes.tails("bringup"))
    assert bringup.poll() is None, processes.tails("bringup")
    # By default the loop's processes run under SCHED_FIFO, bringup and the recorder
    # one priority below.
    pollers = processes.tree(bringup, named=POLLER_NAME)
    programs = [pid for pid in processes.tree(bringup) if pid not in pollers]
    policies = {}
    for pid in programs:
        policies[python_program(pid)] = (os.sched_getscheduler(pid),
                                          os.sched_getparam(pid).sched_priority)
    loop = RT_PRIORITY
    if os.geteuid() == 0:  # root: permitted
        expected = {"bringup": (os.SCHED_FIFO, loop - 1), "record": (os.SCHED_FIFO, loop - 1),
                    "sim_node": (os.SCHED_FIFO, loop), "controllers_node": (os.SCHED_FIFO, loop)}
    else:
        expected = dict.fromkeys(("bringup", "record", "sim_node", "controllers_node"),
                                 (os.SCHED_OTHER, 0))
    assert policies == expected, policies
    # On the wall clock, with a CPU for each: the sim and the controllers each on its own.
    cpus = sorted(os.sched_getaffinity(0))
    affinity = {}
    for pid in programs:
        affinity[python_program(pid)] = sorted(os.sched_getaffinity(pid))
    if len(cpus) >= 2:
        assert affinity == {"bringup": cpus, "record": cpus, "sim_node": [cpus[0]],
                            "controllers_node": [cpus[1]]}, affinity
    # Under SCHED_FIFO on a kernel without a cpuidle driver the wake-up latency request
    # cannot keep a CPU from halting: a SCHED_IDLE poller on each CPU does it.
    if os.geteuid() == 0 and cpuidle_driver() is None:
        assert sorted(sorted(os.sched_getaffinity(pid)) for pid in pollers) == [
            [cpu] for cpu in cpus], pollers
        assert {os.sched_getscheduler(pid) for pid in pollers} == {os.SCHED_IDLE}
    else:
        assert pollers == []
    # The children first: killed after bringup, they would get its parent-death
    # SIGTERM and close the bag (that path is tests/test_bringup_sigkill.py's).
    for pid in sorted(processes.tree(bringup), key=lambda pid: pid == bringup.pid):
        os.kill(pid, signal.SIGKILL)
    wait_until(lambda: not processes.tree(bringup), 10.0, what="every process gone")
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:  # what was on its way to the probe
        ros_node.spin_once(timeout_sec=0.01)
    heard = max(torque.messages)  # the newest torque the graph published (as far as seen)
    ros_node.destroy_subscription(torque.subscription)
    assert not (tmp_path / "killed" / "metadata.yaml").exists()  # killed: no metadata, no summary

    recovered = bag_reader.read_bag(tmp_path / "killed")
    report = recovered.metadata["recovered"]
    assert report["decoded_bytes"] == report["file_bytes"] > 2 * 2 ** 20, report  # all on disk
    for name in ("/hip/sensors", "/hip/torque", "/hip/force", "/hip/valve_command", "/clock"):
        topic = recovered.topics[name]
        assert len(topic.messages) > 1000, name
        assert topic.times_ns == sorted(topic.times_ns), name
    torques = [m.sequence for m in recovered.topics["/hip/torque"].messages]
    assert torques == sorted(set(torques))  # in order, never twice
    samples_per_mib = len(torques) / (report["decoded_bytes"] / 2 ** 20)
    lost_samples = heard - torques[-1]
    # Bounded: the open chunk plus the writer's queue, a few chunks' worth at most.
    assert lost_samples < 3 * samples_per_mib, (lost_samples, samples_per_mib)
    print(f"\nSIGKILL of the graph: recovered {report['messages']} messages "
          f"({report['decoded_bytes']} bytes, every byte on disk), torque samples up to "
          f"{torques[-1]}; the probe had heard up to {heard}: lost the last {lost_samples} "
          f"samples ({lost_samples / samples_per_mib:.2f} chunks of 1 MiB); reading stopped: "
          f"{report['stopped']}")


def _thread_policies(pids: list[int]) -> dict[str, set[int]]:
    """Python program name -> the scheduling policies of its threads, for the live ``pids``."""
    policies: dict[str, set[int]] = {}
    for pid in pids:
        program = python_program(pid)
        if program is None:
            continue  # gone, or not yet exec'd by its launcher (setpriv)
        try:
            found = {os.sched_getscheduler(int(task.name))
                     for task in Path(f"/proc/{pid}/task").iterdir()}
        except OSError:
            continue  # gone meanwhile
        policies.setdefault(program, set()).update(found)
    return policies


def test_without_the_right_to_sched_fifo_bringup_says_so_once_and_runs_normally(processes):
    """No CAP_SYS_NICE (setpriv drops it; this machine's rtprio limit is 0 for all).

    bringup's default SCHED_FIFO is refused: bringup says so once, no child
    tries, every process runs under the normal scheduler, the monitor's
    batch thread yields (SCHED_IDLE) as with ``--rt-priority 0``, and the run
    ends normally.
    """
    assert RT_PRIORITY > 0  # the default asks for SCHED_FIFO
    no_sys_nice = ("setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice", "--")
    bringup = processes.start("hipwalk_bringup", "bringup", "--timing", "realtime",
                              "--duration", "8", prefix=no_sys_nice)
    seen: dict[str, set[int]] = {}

    def yielded() -> bool:
        for program, found in _thread_policies(processes.tree(bringup)).items():
            seen.setdefault(program, set()).update(found)
        # The monitor yields the moment bringup starts the sim: that process may not be
        # in the tree yet; wait until every program of the run has been seen too.
        return (os.SCHED_IDLE in seen.get("bringup", set())
                and {"sim_node", "controllers_node"} <= set(seen)) or bringup.poll() is not None

    wait_until(yielded, 120.0, what="bringup's monitor under SCHED_IDLE")
    assert bringup.wait(timeout=120.0) == 0, processes.output("bringup")
    out = processes.output("bringup")
    assert out.count("not permitted") == 1, out
    assert (f"bringup: SCHED_FIFO priority {RT_PRIORITY - 1} not permitted" in out
            and "and so do the sim or driver and the controllers" in out), out
    assert "the monitor takes its batches under SCHED_IDLE" in out, out
    assert seen == {"bringup": {os.SCHED_OTHER, os.SCHED_IDLE},
                    "sim_node": {os.SCHED_OTHER},
                    "controllers_node": {os.SCHED_OTHER}}, seen


def test_driver_estop_latches_the_arduinos_valves_safe_until_reset(processes, ros_node, tmp_path):
    """Emulator + real driver: estop clears the enable bit at once and holds it; reset releases."""
    link, events_path = tmp_path / "arduino", tmp_path / "events.jsonl"
    processes.start("hipwalk_driver", "arduino_emulator", "--link", str(link),
                    "--events", str(events_path))
    wait_until(link.is_symlink, 60.0, what="the emulator's pty")
    levels: dict[str, int] = {}
    commands = ros_node.create_publisher(ValveCommand, "/hip/valve_command", topics.COMMAND_QOS)

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == "arduino_driver: hip valve":
                levels[status.message] = status.level[0]

    diagnostics = ros_node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics,
                                               topics.STATE_QOS)
    processes.start("hipwalk_driver", "driver_node", "--ros-args", "-p", f"driver.port:={link}")

    def stream(seconds: float) -> None:  # a controller's commands, every 5 ms
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            commands.publish(ValveCommand(valve_current_a=CENTRE_A + 0.001, enable=True))
            ros_node.spin_once(timeout_sec=0.005)

    def events() -> list[dict]:
        return [e for e in read_events(events_path) if e.get("event") in ("safe", "active")]

    try:
        wait_until(lambda: commands.get_subscription_count() > 0, 60.0, ros_node.spin_once,
                   "the driver")
        deadline = time.monotonic() + 60.0
        while not (events() and events()[-1]["event"] == "active"):
            assert time.monotonic() < deadline, "the valve never became active"
            stream(0.2)
        client = ros_node.create_client(Trigger, "/arduino_driver/estop")
        assert client.wait_for_service(timeout_sec=30.0)
        stream(0.2)  # the controller's commands keep coming, also while the call is handled
        estop_ns = time.monotonic_ns()
        answer = call_until_answered(lambda: client.call_async(Trigger.Request()), 30.0,
                                     lambda: stream(0.01), "/arduino_driver/estop")  # latching
        assert answer.success
        ros_node.destroy_client(client)
        stream(1.0)  # not forwarded while latched
        after = [e for e in events() if e["wall_ns"] > estop_ns]
        # Safe (enable bit cleared: "disabled"; on a loaded machine the Arduino's
        # watchdog may have come first), and never active while latched.
        assert after and after[0]["event"] == "safe", after
        assert after[0]["reason"] in ("disabled", "watchdog"), after
        assert not [e for e in after if e["event"] == "active"], after
        wait_until(lambda: levels.get("safe (spool centred): e-stop latched (call the reset "
                                      "service)") == 2, 10.0, ros_node.spin_once, "ERROR e-stop")
        assert call(ros_node, "/arduino_driver/reset").success
        reset_ns = time.monotonic_ns()
        deadline = time.monotonic() + 30.0
        while not any(e["event"] == "active" and e["wall_ns"] > reset_ns for e in events()):
            assert time.monotonic() < deadline, "the valve never became active after the reset"
            stream(0.2)
    finally:
        ros_node.destroy_subscription(diagnostics)
        ros_node.destroy_publisher(commands)
    print(f"\ndriver e-stop: the Arduino's valve safe ({after[0]['reason']}) "
          f"{(after[0]['wall_ns'] - estop_ns) * 1e-6:.1f} ms (wall) after the estop call started")


def test_a_diverging_plant_ends_the_sim_with_exit_3_and_bringup_names_it(processes, ros_node):
    # A spool bandwidth of 3 kHz is beyond what the plant's 0.5 ms RK4 step integrates
    # (2 pi f h = 9.4 > 2.8): the plant state diverges within ~0.1 s of simulated time.
    # The parameter is the plant's only (the controllers do not model the spool).
    bringup = processes.start("hipwalk_bringup", "bringup", "--duration", "2", "--quiet",
                              "-p", "actuator.spool_natural_freq_hz:=3000.0")
    wait_until(lambda: bringup.poll() is not None, 240.0, ros_node.spin_once, "bringup to finish")
    output = processes.output("bringup")
    assert bringup.returncode == 1, output
    assert "sim_node exited with code 3; stopping the rest" in output, output
    assert "plant failure on leg hip at sim time" in output and "diverged" in output, output
    assert "Tracking metrics" not in output   # no table for a run that failed
