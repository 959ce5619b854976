"""Graph tests of the hybrid controller and the passive gait in the real nodes.

The nodes and the offline simulator run the same cascade.trajectory_step, so
in lockstep the graph must reproduce the offline run sample for sample with
``trajectory.controller:=hybrid`` and ``gait.name:=passive`` as well; and a
live switch to the passive gait keeps theta1d continuous.
"""
from __future__ import annotations

import numpy as np
from rclpy.parameter_client import AsyncParameterClient

from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR
from hipwalk_msgs.msg import HipTorque
from hipwalk_sim.core.closed_loop import run_closed_loop

from graph import Recorder, wait_until
from test_graph_lockstep import run_lockstep
from test_graph_parameters import set_parameter

DURATION_S = 1.5


def test_hybrid_controller_on_the_passive_gait_agrees_with_offline(processes, ros_node):
    extra = ["-p", "trajectory.controller:=hybrid", "-p", "gait.name:=passive"]
    torque, _ = run_lockstep(processes, ros_node, DURATION_S, extra)
    cfg = load_config(CONFIG_DIR, overrides={"trajectory.controller": "hybrid"})
    offline = run_closed_loop(cfg, "passive", duration_s=DURATION_S)
    n = int(DURATION_S * 1000)
    graph_error = np.array([torque.messages[k].theta1_error_rad for k in range(n)])
    graph_torque = np.array([torque.messages[k].hip_torque_nm for k in range(n)])
    graph_desired = np.array([torque.messages[k].theta1_desired_rad for k in range(n)])
    np.testing.assert_allclose(graph_desired, offline.series["theta1d"][:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(graph_error, offline.series["error_measured"][:n], rtol=0, atol=1e-6)
    np.testing.assert_allclose(graph_torque, offline.series["torque"][:n], rtol=0, atol=1e-6)
    # It can fail: the paper's controller on the same gait commands another torque.
    paper = run_closed_loop(load_config(CONFIG_DIR), "passive", duration_s=DURATION_S)
    assert np.max(np.abs(paper.series["torque"][:n] - graph_torque)) > 1e-2


def test_live_switch_to_the_passive_gait_and_the_hybrid_controller(processes, ros_node):
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    processes.start("hipwalk_control", "trajectory_node")
    processes.start("hipwalk_control", "force_node")
    client = AsyncParameterClient(ros_node, "trajectory_controller")
    assert client.wait_for_services(timeout_sec=60.0)
    wait_until(lambda: torque.subscription.get_publisher_count() > 0, 60.0, ros_node.spin_once,
               "trajectory_node")
    sim = processes.start("hipwalk_sim", "sim_node", "--ros-args", "-p", "duration_s:=3.0",
                          "-p", "min_sensor_subscribers:=2")
    wait_until(lambda: len(torque.messages) > 1200, 120.0, ros_node.spin_once, "1.2 s of walking")

    def heading_to_zero() -> bool:
        # theta1d continues only if the switch lands inside the passive gait's range
        # (+-0.238 rad; outside it, matching_phase takes its nearest extreme): switch
        # while theta1d falls from a peak towards 0, which leaves half a second.
        newest = max(torque.messages)
        if newest - 1 not in torque.messages:
            return False
        now, before = (torque.messages[k].theta1_desired_rad for k in (newest, newest - 1))
        return abs(now) < 0.2 and abs(now) < abs(before)

    wait_until(heading_to_zero, 60.0, ros_node.spin_once, "theta1d heading towards 0")
    for name, value in (("trajectory.controller", "hybrid"), ("gait.name", "passive")):
        result = set_parameter(ros_node, client, name, value)
        assert result.successful, result.reason
    switched_after = max(torque.messages)
    wait_until(lambda: sim.poll() is not None, 240.0, ros_node.spin_once, "the sim to finish")
    wait_until(lambda: len(torque.messages) >= 3000, 60.0, ros_node.spin_once, "the last messages")
    theta1d = np.array([torque.messages[k].theta1_desired_rad for k in range(3000)])
    passive = load_config(CONFIG_DIR).gaits.get("passive")
    # Continuous through the switch: no step beyond either gait's travel in 1 ms (+ 5 %).
    max_rate = max(0.3 * np.pi, 2.0 * passive.amplitude_rad * passive.omega_radps)
    assert np.max(np.abs(np.diff(theta1d))) < max_rate * 1e-3 * 1.05
    # After the switch the reference is the passive gait's (its range, not +-0.3 rad).
    after = theta1d[switched_after + 50:]
    lo, hi = min(after), max(after)
    assert hi < 0.3 - 0.03 and lo > -0.3 + 0.03
    errors = np.array([torque.messages[k].theta1_error_rad for k in range(switched_after, 3000)])
    assert np.max(np.abs(errors)) < 0.05
