"""Graph tests of the hybrid controller and the passive gait in the real nodes.

The nodes and the offline simulator run the same cascade.trajectory_step, so
in lockstep the graph must reproduce the offline run sample for sample with
``trajectory.controller:=hybrid`` and ``gait.name:=passive`` as well; and a
live switch to the passive gait keeps theta1d continuous.
"""
from __future__ import annotations

import os
import signal
import time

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


#: The live-switch test's run, s, and the latest sample time for the switch, s.
SWITCH_RUN_S = 5.0
SWITCH_BY_S = 3.5
#: With the sim stopped, nothing new heard for this long: all the graph sent has arrived, s.
DRAINED_AFTER_S = 1.0


def test_live_switch_to_the_passive_gait_and_the_hybrid_controller(processes, ros_node):
    """Switched mid-walk, theta1d stays continuous and follows the passive gait.

    theta1d continues only if the switch lands inside the passive gait's range
    (+-0.238 rad; outside it, matching_phase takes its nearest extreme). On a
    loaded machine this test's listener lags the graph by hundreds of samples,
    so the switch is made with the sim stopped (SIGSTOP; in lockstep the graph
    then waits for it), once everything the graph sent has been heard, and the
    checks start where the recorded theta1d shows the switch.
    """
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    processes.start("hipwalk_control", "trajectory_node")
    processes.start("hipwalk_control", "force_node")
    client = AsyncParameterClient(ros_node, "trajectory_controller")
    assert client.wait_for_services(timeout_sec=60.0)
    wait_until(lambda: torque.subscription.get_publisher_count() > 0, 60.0, ros_node.spin_once,
               "trajectory_node")
    sim = processes.start("hipwalk_sim", "sim_node", "--ros-args", "-p",
                          f"duration_s:={SWITCH_RUN_S}", "-p", "min_sensor_subscribers:=2")
    wait_until(lambda: len(torque.messages) > 1200, 120.0, ros_node.spin_once, "1.2 s of walking")

    heard = {"count": -1, "since": 0.0}

    def all_heard() -> bool:
        # The sim stopped: nothing new for a while, so what was on its way has arrived.
        # (Its last sample may stay unanswered: after a stall the lockstep sim may have
        # sent the next one before the answer came.)
        count = len(torque.messages)
        now = time.monotonic()
        if count != heard["count"]:
            heard.update(count=count, since=now)
            return False
        return now - heard["since"] >= DRAINED_AFTER_S

    requested_at = None
    while requested_at is None:
        os.kill(sim.pid, signal.SIGSTOP)
        try:
            heard["count"] = -1
            wait_until(all_heard, 60.0, ros_node.spin_once, "every torque the graph sent")
            newest = max(torque.messages)  # the last sample the trajectory node answered
            assert newest < SWITCH_BY_S * 1000, "no switch point found in time"
            now_rad = torque.messages[newest].theta1_desired_rad
            before = torque.messages.get(newest - 1)
            # Well inside the range and heading towards 0: half a second to its edge.
            if before is not None and abs(now_rad) < 0.2 \
                    and abs(now_rad) < abs(before.theta1_desired_rad):
                for name, value in (("trajectory.controller", "hybrid"),
                                    ("gait.name", "passive")):
                    result = set_parameter(ros_node, client, name, value)
                    assert result.successful, result.reason
                requested_at = newest + 1
        finally:
            os.kill(sim.pid, signal.SIGCONT)
        if requested_at is None:
            time.sleep(0.02)  # the walk goes on a few samples before the next look
    n = round(SWITCH_RUN_S * 1000)
    wait_until(lambda: sim.poll() is not None, 240.0, ros_node.spin_once, "the sim to finish")
    wait_until(lambda: len(torque.messages) >= n, 60.0, ros_node.spin_once, "the last messages")
    theta1d = np.array([torque.messages[k].theta1_desired_rad for k in range(n)])
    # The average walk, sample for sample (the offline reference), up to the switch.
    sine = run_closed_loop(load_config(CONFIG_DIR), "average", duration_s=SWITCH_RUN_S)
    departed = np.flatnonzero(np.abs(theta1d - sine.series["theta1d"][:n]) > 1e-9)
    assert departed.size > 0, "theta1d never left the average walk: no switch"
    switched_at = int(departed[0])
    assert switched_at >= requested_at
    assert abs(theta1d[switched_at]) < 0.238   # inside the passive gait's range
    passive = load_config(CONFIG_DIR).gaits.get("passive")
    # Continuous through the switch: no step beyond either gait's travel in 1 ms (+ 5 %).
    max_rate = max(0.3 * np.pi, 2.0 * passive.amplitude_rad * passive.omega_radps)
    assert np.max(np.abs(np.diff(theta1d))) < max_rate * 1e-3 * 1.05
    # After the switch the reference is the passive gait's (its range, not +-0.3 rad).
    after = theta1d[switched_at:]
    assert after.size > 1000
    assert np.max(after) < 0.3 - 0.03 and np.min(after) > -0.3 + 0.03
    errors = np.array([torque.messages[k].theta1_error_rad for k in range(switched_at, n)])
    assert np.max(np.abs(errors)) < 0.05
