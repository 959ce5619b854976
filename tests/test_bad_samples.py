"""Sensor samples the controllers cannot use: answered with the safe state, never a crash.

Real controller processes on the wall clock (no sim): this test publishes the
samples on ``/hip/sensors`` (as a driver bug or a foreign publisher could) and
reads ``/hip/valve_command``. Absurd but finite values (piston 6.4 m,
pressures 64 MPa, knee 190 rad) once made the lever geometry raise inside the
sensor callback, and the exception ended the controllers' process.
"""
from __future__ import annotations

import time

import pytest

from hipwalk_control.ros import topics
from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR
from hipwalk_msgs.msg import HipSensors, ValveCommand

from graph import wait_until

CONFIG = load_config(CONFIG_DIR)
CENTRE_A = CONFIG.actuator.valve_current_center_a
#: What a driver bug sent: every field absurd, and finite.
ABSURD = {"chamber_1_pressure_pa": 64.0e6, "chamber_2_pressure_pa": 64.0e6,
          "piston_position_m": 6.4, "knee_angle_rad": 190.0}
#: (label, what to start: (executable, ROS arguments), ...)
LAYOUTS = {
    "controllers_node": (("controllers_node", ()),),
    "controllers_node, hybrid law": (("controllers_node",
                                      ("-p", "trajectory.controller:=hybrid")),),
    "trajectory_node + force_node": (("trajectory_node", ()), ("force_node", ())),
}


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_absurd_samples_are_answered_safe_logged_by_field_and_the_controllers_run_on(
        processes, ros_node, layout):
    commands: list[ValveCommand] = []
    sensors = ros_node.create_publisher(HipSensors, "/hip/sensors", topics.SENSOR_QOS)
    valve = ros_node.create_subscription(ValveCommand, "/hip/valve_command", commands.append,
                                         topics.COMMAND_PUBLISHER_QOS)
    started = {name: processes.start("hipwalk_control", name, "--ros-args", *args)
               for name, args in LAYOUTS[layout]}
    wait_until(lambda: sensors.get_subscription_count() >= len(started)
               and valve.get_publisher_count() > 0, 60.0, ros_node.spin_once, "the controllers")
    t0_ns = time.time_ns()
    x_m = CONFIG.actuator.stroke_m / 2

    def answered(k: int) -> ValveCommand | None:
        return next((c for c in commands if c.sequence == k), None)

    def sample(k: int, **fields: float) -> HipSensors:
        values = {"chamber_1_pressure_pa": 3.0e5, "chamber_2_pressure_pa": 3.0e5,
                  "piston_position_m": x_m, "knee_angle_rad": 0.0, **fields}
        msg = HipSensors(sequence=k, **values)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t0_ns + k * 1_000_000,
                                                                1_000_000_000)
        return msg

    def send(first: int, count: int, **fields: float) -> None:
        """Samples ``first`` .. ``first + count - 1``, each sent (again) until answered:
        best effort may lose one, and the force node's time is the stamps."""
        for k in range(first, first + count):
            msg = sample(k, **fields)
            deadline = time.monotonic() + 60.0
            while answered(k) is None:
                assert time.monotonic() < deadline, f"sample {k} never answered ({layout})"
                for name, process in started.items():
                    assert process.poll() is None, f"{name} ended: {processes.output(name)}"
                sensors.publish(msg)
                ros_node.spin_once(timeout_sec=0.02)

    def said(words: str, k: int, **fields: float) -> None:
        """Wait until every process has logged ``words``, sending sample ``k`` again
        meanwhile (best effort: the trajectory node may have lost the burst)."""
        msg = sample(k, **fields)

        def spin() -> None:
            sensors.publish(msg)
            ros_node.spin_once(timeout_sec=0.05)

        wait_until(lambda: all(words in processes.output(name) for name in started), 30.0,
                   spin, f"every controller to log {words!r}")

    try:
        send(0, 100)
        assert answered(99).enable  # commanding
        bad_start = time.monotonic()
        send(100, 20, **ABSURD)  # 20 in a row, all fields absurd
        said("chamber_1_pressure_pa = 64000000.0 Pa, outside", 119, **ABSURD)
        # The log lines are throttled (1 s per call site): so that the next burst is said too.
        time.sleep(1.1)
        send(120, 50, piston_position_m=6.4)  # 50 with only the piston absurd
        said("piston_position_m = 6.4 m, outside", 169, piston_position_m=6.4)
        bad_s = time.monotonic() - bad_start
        send(170, 100)  # good again
        wait_until(lambda: all(answered(k) is not None for k in range(170, 270)), 30.0,
                   ros_node.spin_once, "the good samples answered")
    finally:
        ros_node.destroy_publisher(sensors)
        ros_node.destroy_subscription(valve)
    for name, process in started.items():
        assert process.poll() is None, f"{name} ended: {processes.output(name)}"
    for k in range(100, 170):  # each absurd sample: the valve's safe state
        command = answered(k)
        assert not command.enable and command.valve_current_a == CENTRE_A, (k, command)
    assert answered(269).enable  # commanding again (the estimator restarted on good samples)
    assert sum(answered(k).enable for k in range(170, 270)) > 90
    logs = {name: processes.output(name) for name in started}
    for log in logs.values():
        assert "Traceback" not in log and "unexpected error" not in log, log
    # The force controller (and in the separate pair the trajectory node as well) names
    # the field and its value, throttled: a line per second at most, not one per sample.
    force_log = logs.get("force_node", logs.get("controllers_node"))
    lines = [line for line in force_log.splitlines() if "unusable sensor sample" in line]
    by_node = {node: sum(f"[{node}]" in line for line in lines)
               for node in ("force_controller", "trajectory_controller")}
    assert 2 <= by_node["force_controller"] <= 2 + bad_s, lines
    if "controllers_node" in started:  # both nodes of one process log to it
        assert 2 <= by_node["trajectory_controller"] <= 2 + bad_s, lines
