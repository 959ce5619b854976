"""Graph tests through bringup: two legs, Ctrl-C, a dying child, bad parameters."""
from __future__ import annotations

import os
import signal
import subprocess

import numpy as np
import pytest

from hipwalk_msgs.msg import HipTorque

from graph import Recorder, wait_until
from hipwalk_control.ros.install_paths import executable


def test_two_legs_walk_in_antiphase(processes, ros_node):
    left = Recorder(ros_node, HipTorque, "/left/hip/torque")
    right = Recorder(ros_node, HipTorque, "/right/hip/torque")
    bringup = processes.start("hipwalk_bringup", "bringup", "--legs", "2", "--duration", "2",
                              "--quiet")
    wait_until(lambda: bringup.poll() is not None, 240.0, ros_node.spin_once, "bringup to finish")
    assert bringup.returncode == 0, processes.output("bringup")
    common = sorted(set(left.messages) & set(right.messages))
    # The graph publishes every sample (lockstep); this probe, one callback per spin,
    # can fall more than its 1000-deep history behind on a loaded machine (1185 of
    # 2000 heard by both recorders once). What is judged is what it heard.
    assert len(common) > 200 and sum(k >= 1000 for k in common) > 100, len(common)
    theta_left = np.array([left.messages[k].theta1_desired_rad for k in common])
    theta_right = np.array([right.messages[k].theta1_desired_rad for k in common])
    np.testing.assert_allclose(theta_right, -theta_left, atol=1e-12)
    assert np.max(np.abs(theta_left)) > 0.25  # the gait really moves
    for record in (left, right):
        errors = np.array([record.messages[k].theta1_error_rad for k in common if k >= 1000])
        assert np.max(np.abs(errors)) < 0.03
    output = processes.output("bringup")
    assert "Tracking metrics" in output and "| left | right |" in output


def test_ctrl_c_stops_every_process_without_traceback(processes, ros_node):
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    bringup = processes.start("hipwalk_bringup", "bringup")  # runs until interrupted
    wait_until(lambda: len(torque.messages) > 200, 120.0, ros_node.spin_once, "the graph running")
    assert len(processes.tree(bringup)) >= 3  # bringup, sim, controllers_node
    os.killpg(bringup.pid, signal.SIGINT)
    bringup.wait(timeout=15.0)
    output = processes.output("bringup")
    assert bringup.returncode == 0, output
    assert "Traceback" not in output
    # The valves were put in their safe state before the children were stopped.
    assert "bringup: /sim/estop: e-stop latched" in output, output
    assert "[sim]: e-stop: every valve held in its safe state" in output, output
    wait_until(lambda: not processes.tree(bringup), 5.0, what="no process left behind")


@pytest.mark.parametrize("controllers, victim", [("combined", "controllers_node"),
                                                 ("separate", "force_node")])
def test_a_dying_child_stops_the_rest_and_names_it(processes, ros_node, controllers, victim):
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    bringup = processes.start("hipwalk_bringup", "bringup", "--quiet", "--controllers",
                              controllers)
    wait_until(lambda: len(torque.messages) > 200, 120.0, ros_node.spin_once, "the graph running")
    victims = processes.tree(bringup, named=victim)
    assert len(victims) == 1
    os.kill(victims[0], signal.SIGKILL)
    bringup.wait(timeout=20.0)
    assert bringup.returncode != 0
    assert f"{victim} exited with code" in processes.output("bringup")
    wait_until(lambda: not processes.tree(bringup), 5.0, what="no process left behind")


def test_bad_parameter_is_refused_at_start_with_its_reason():
    for package, name, param, word in (
            ("hipwalk_control", "trajectory_node", "trajectory.lambda_per_s:=0.0", "lambda_per_s"),
            ("hipwalk_control", "trajectory_node", "trajectory.boundary_layer_radps:=-0.5",
             "boundary_layer_radps"),
            ("hipwalk_control", "trajectory_node", "gait.name:=sprint", "unknown gait"),
            ("hipwalk_control", "trajectory_node", "actuator.lever_angle_rad:=0.0", "moment arm vanishes"),
            ("hipwalk_control", "force_node", "force.kv_npers:=-3.0", "kv_npers"),
            ("hipwalk_sim", "sim_node", "sim.step_s:=0.0003", "step_s")):
        result = subprocess.run([str(executable(package, name)), "--ros-args", "-p", param],
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 2, (name, param, result.stdout, result.stderr)
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and word in lines[0], (name, param, result.stderr)


def _rows(output: str) -> dict[str, str]:
    """The metrics table's rows: metric -> its value cells (one per leg), joined by '|'."""
    rows = {}
    for line in output.splitlines():
        if line.startswith("| ") and line.endswith(" |") and not line.startswith("| metric"):
            # " | " between cells: a metric's name may hold a bar ("|error| at ...").
            metric, *values = line[2:-2].split(" | ")
            rows[metric] = "|".join(values)
    return rows


def _metrics(processes, label: str, *argv: str) -> dict[str, str]:
    bringup = processes.start("hipwalk_bringup", "bringup", "--duration", "2", "--settle", "1",
                              "--quiet", *argv, label=label)
    wait_until(lambda: bringup.poll() is not None, 240.0, what=f"the {label} run")
    output = processes.output(label)
    assert bringup.returncode == 0, output
    return _rows(output.split("Tracking metrics", 1)[1])


def test_combined_controllers_give_the_same_run_as_separate_processes(processes):
    # Lockstep is deterministic: one process for both controllers of the leg must
    # change nothing but the wiring (same nodes, names, topics and laws).
    tables = {mode: _metrics(processes, mode, "--controllers", mode)
              for mode in ("combined", "separate")}
    assert tables["combined"]["samples received"] == "2000"
    assert tables["combined"] == tables["separate"]


def test_two_legs_in_one_process_give_the_same_run_as_a_process_per_leg(processes):
    # Same nodes, names, topics and laws, in one process: nothing but the wiring
    # changes, and the right leg is still the mirrored one.
    tables = {mode: _metrics(processes, mode, "--legs", "2", "--controllers", mode)
              for mode in ("shared", "combined")}
    assert tables["shared"]["samples received"] == "2000|2000"
    assert tables["shared"] == tables["combined"]
    positive, negative = (tables["shared"][f"|error| at {sign} peaks (rad)"].split("|")
                          for sign in ("positive", "negative"))
    assert positive[1] == negative[0] == "n/a"  # the right leg walks in antiphase
