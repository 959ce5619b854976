"""Run-time parameter changes: validated before they apply; the gait switches live."""
from __future__ import annotations

import numpy as np
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from hipwalk_msgs.msg import HipTorque

from graph import Recorder, call_until_answered, wait_until


def set_parameter(ros_node, client: AsyncParameterClient, name: str, value):
    """Set one parameter (a value set twice is set once: safe to resend)."""
    return call_until_answered(lambda: client.set_parameters([Parameter(name, value=value)]),
                               30.0, ros_node.spin_once, f"set_parameters {name}").results[0]


def test_gait_switches_live_and_bad_values_are_refused(processes, ros_node):
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    processes.start("hipwalk_control", "trajectory_node")
    processes.start("hipwalk_control", "force_node")
    client = AsyncParameterClient(ros_node, "trajectory_controller")
    assert client.wait_for_services(timeout_sec=60.0)
    wait_until(lambda: torque.subscription.get_publisher_count() > 0, 60.0, ros_node.spin_once,
               "trajectory_node")
    sim = processes.start("hipwalk_sim", "sim_node", "--ros-args", "-p", "duration_s:=4.0",
                          "-p", "min_sensor_subscribers:=2")

    # The descriptors are the schema's (parameters.schema.yaml): description, unit, range.
    lam = call_until_answered(lambda: client.describe_parameters(["trajectory.lambda_per_s"]),
                              30.0, ros_node.spin_once, "describe_parameters").descriptors[0]
    assert lam.description.endswith("[1/s]") and lam.additional_constraints == "> 0"
    assert lam.floating_point_range[0].from_value == 0.0
    refused = set_parameter(ros_node, client, "trajectory.lambda_per_s", -1.0)
    assert not refused.successful and "lambda_per_s" in refused.reason
    refused = set_parameter(ros_node, client, "gait.name", "sprint")
    assert not refused.successful and "unknown gait" in refused.reason

    wait_until(lambda: len(torque.messages) > 1500, 120.0, ros_node.spin_once, "1.5 s of walking")
    accepted = set_parameter(ros_node, client, "gait.name", "brisk")
    assert accepted.successful, accepted.reason
    switched_after = max(torque.messages)
    wait_until(lambda: sim.poll() is not None, 240.0, ros_node.spin_once, "the sim to finish")
    # Reliable with a 1000-deep history: on a loaded machine this probe may still
    # miss a few; judge the samples that arrived (nearly all of them).
    wait_until(lambda: max(torque.messages) >= 3999, 10.0, ros_node.spin_once, "the last message")
    seq = np.array(sorted(torque.messages))
    assert seq.size > 3600
    theta1d = np.array([torque.messages[k].theta1_desired_rad for k in seq])
    assert np.all(np.isfinite([torque.messages[k].s_radps for k in seq]))
    # Continuous through the switch: no step larger than the brisk gait's travel
    # over the gap between two received samples.
    steps = np.abs(np.diff(theta1d)) / np.diff(seq)
    assert np.max(steps) < 0.3 * 2 * np.pi * 1e-3 * 1.05
    # Before: average walk (period 2 s); after: brisk (period 1 s): count zero crossings.
    def crossings(values):
        return int(np.count_nonzero(np.signbit(values[1:]) != np.signbit(values[:-1])))
    before = theta1d[(seq >= 200) & (seq < 1400)]
    after = theta1d[(seq >= switched_after + 100) & (seq < switched_after + 1300)]
    assert crossings(before) == 1       # 1.2 s of a 2 s period
    assert crossings(after) in (2, 3)   # 1.2 s of a 1 s period
    # The loop stays closed after the switch. The brisk walk tracks poorly where
    # the knee stop hits (the paper's finding; offline: max |e| ~0.25 rad):
    # bounded, not diverging.
    errors = np.array([torque.messages[k].theta1_error_rad for k in seq if k >= switched_after + 500])
    assert np.max(np.abs(errors)) < 0.35


def test_driver_parameters_are_described_by_the_schema(processes, ros_node, tmp_path):
    from hipwalk_driver.core import calibration as cal
    from source_tree import CONFIG_DIR

    schema = cal.driver_schema(CONFIG_DIR)
    # No Arduino: the driver retries the port in the background; its parameters are up.
    processes.start("hipwalk_driver", "driver_node", "--ros-args",
                    "-p", f"driver.port:={tmp_path / 'no_arduino'}")
    client = AsyncParameterClient(ros_node, "arduino_driver")
    assert client.wait_for_services(timeout_sec=60.0)
    names = ["driver.stall_timeout_ms", "driver.calibration.leg1.valve.gain_counts_per_a",
             "driver.watchdog_ms"]
    stall, gain, watchdog = call_until_answered(lambda: client.describe_parameters(names), 30.0,
                                                ros_node.spin_once,
                                                "describe_parameters").descriptors
    spec = schema["driver"]["stall_timeout_ms"]
    assert stall.description == f"{spec.description} [ms]" and stall.additional_constraints == "> 0"
    assert (stall.floating_point_range[0].from_value, stall.floating_point_range[0].to_value) == (
        0.0, 1.0e12)
    valve = schema[f"driver.calibration.{cal.EACH_LEG}.valve"]["gain_counts_per_a"]
    assert gain.description.startswith(valve.description) and gain.additional_constraints == "finite"
    assert watchdog.additional_constraints == "> 0, <= 50"
    refused = set_parameter(ros_node, client, "driver.stall_timeout_ms", 0.0)
    assert not refused.successful and "driver.stall_timeout_ms must be > 0" in refused.reason
    refused = set_parameter(ros_node, client, "driver.watchdog_ms", 80)
    assert not refused.successful and "watchdog_ms must be <= 50" in refused.reason
