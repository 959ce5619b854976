"""Graph tests: the real sim, trajectory and force nodes in lockstep mode.

One 3 s run of the average walk (module fixture) serves the checks of
tracking, rate and agreement with the offline simulator.
"""
from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR
from hipwalk_msgs.msg import ForceState, HipTorque
from hipwalk_sim.core.closed_loop import run_closed_loop

from graph import Processes, Recorder, wait_until

DURATION_S = 3.0
SETTLE_S = 1.5


def run_lockstep(processes: Processes, ros_node, duration_s: float, extra: list[str] | None = None,
                 namespace: str = "", stall: tuple[str, int, float] | None = None
                 ) -> tuple[Recorder, Recorder]:
    """Start the controllers, then the sim for ``duration_s``; return torque and force recorders.

    ``stall``: (process label, sample, seconds): that process is stopped (SIGSTOP)
    for that long once the torque of that sample has arrived, as a loaded
    machine can stop it.
    """
    extra = extra or []
    ns_args = ["-r", f"__ns:=/{namespace}"] if namespace else []
    processes.start("hipwalk_control", "trajectory_node", "--ros-args", *ns_args, *extra)
    processes.start("hipwalk_control", "force_node", "--ros-args", *ns_args, *extra)
    prefix = f"/{namespace}" if namespace else ""
    torque = Recorder(ros_node, HipTorque, f"{prefix}/hip/torque")
    force = Recorder(ros_node, ForceState, f"{prefix}/hip/force")
    wait_until(lambda: torque.subscription.get_publisher_count() > 0
               and force.subscription.get_publisher_count() > 0,
               60.0, ros_node.spin_once, "the controllers' publishers")
    legs = f"['{namespace}']"
    sim = processes.start("hipwalk_sim", "sim_node", "--ros-args", "-p", f"legs:={legs}",
                          "-p", f"duration_s:={duration_s}", "-p", "min_sensor_subscribers:=2",
                          *extra)
    stalled = stall is None

    def spin() -> None:
        nonlocal stalled
        ros_node.spin_once()
        if not stalled and len(torque.messages) > stall[1]:
            stalled = True
            pid = next(p.pid for label, p in processes.running if label == stall[0])
            os.kill(pid, signal.SIGSTOP)
            try:
                time.sleep(stall[2])
            finally:
                os.kill(pid, signal.SIGCONT)

    wait_until(lambda: sim.poll() is not None, 240.0, spin, "the sim to finish")
    assert sim.returncode == 0, processes.output("sim_node")
    n = int(round(duration_s * 1000))
    try:
        wait_until(lambda: len(torque.messages) >= n and len(force.messages) >= n, 10.0,
                   ros_node.spin_once, "the last messages")
    except AssertionError as exc:
        missing = {name: sorted(set(range(n)) - set(recorder.messages))
                   for name, recorder in (("torque", torque), ("force", force))}
        raise AssertionError(f"{exc}: missing {missing}\n"
                             + "\n".join(processes.output(label) for label, _ in processes.running)
                             ) from None
    ros_node.destroy_subscription(torque.subscription)
    ros_node.destroy_subscription(force.subscription)
    return torque, force


@pytest.fixture(scope="module")
def lockstep_run(ros_node, tmp_path_factory):
    # The processes end before the tests run: left running, this run's controllers
    # satisfied the next run's waits for a publisher and for sensor readers, so that
    # sim started before its own controllers had matched (its first messages were
    # then missing once under load).
    group = Processes(tmp_path_factory.mktemp("lockstep"))
    try:
        recorders = run_lockstep(group, ros_node, DURATION_S)
    finally:
        group.stop_all()
    return recorders


def test_force_state_arrives_for_every_control_period(lockstep_run):
    _, force = lockstep_run
    sequences = sorted(force.messages)
    assert sequences == list(range(int(DURATION_S * 1000)))
    stamps = np.array([force.messages[k].header.stamp.sec + force.messages[k].header.stamp.nanosec
                       * 1e-9 for k in sequences])
    np.testing.assert_allclose(np.diff(stamps), 1e-3, atol=1e-9)  # 1 kHz of simulated time


def test_lockstep_graph_tracks_the_average_walk(lockstep_run):
    torque, force = lockstep_run
    settled = [m for k, m in torque.messages.items() if k >= SETTLE_S * 1000]
    errors = np.array([m.theta1_error_rad for m in settled])
    assert np.sqrt(np.mean(errors ** 2)) < 0.01
    assert np.max(np.abs(errors)) < 0.03
    force_errors = np.array([m.force_error_n for k, m in force.messages.items() if k >= SETTLE_S * 1000])
    assert np.sqrt(np.mean(force_errors ** 2)) < 5.0


def test_lockstep_graph_agrees_with_offline_simulator(lockstep_run):
    """Same kernels, same order, same seed: equal up to float rounding (1e-6 tolerance)."""
    torque, force = lockstep_run
    result = run_closed_loop(load_config(CONFIG_DIR), "average", duration_s=DURATION_S)
    n = int(DURATION_S * 1000)
    graph_torque = np.array([torque.messages[k].hip_torque_nm for k in range(n)])
    graph_error = np.array([torque.messages[k].theta1_error_rad for k in range(n)])
    graph_force = np.array([force.messages[k].force_desired_n for k in range(n)])
    np.testing.assert_allclose(graph_error, result.series["error_measured"][:n], rtol=0, atol=1e-6)
    np.testing.assert_allclose(graph_torque, result.series["torque"][:n], rtol=0, atol=1e-6)
    np.testing.assert_allclose(graph_force, result.series["force_desired"][:n], rtol=0, atol=1e-4)
    # The comparison can fail: another gait's offline run does not match.
    other = run_closed_loop(load_config(CONFIG_DIR), "brisk", duration_s=0.5)
    assert np.max(np.abs(other.series["torque"] - result.series["torque"][:500])) > 1e-3


@pytest.mark.parametrize("stalled", ["sim_node", "force_node", "trajectory_node"])
def test_lockstep_result_does_not_depend_on_a_stalled_process(ros_node, tmp_path, stalled):
    """A process stopped for longer than the controllers' sensor timeout (0.1 s) changes nothing.

    On the wall clock the force controller takes that stall for sensor loss
    and commands the valve safe for the sample it last answered; in lockstep
    that must not overtake the answer the sim has not taken yet.
    """
    duration_s = 1.0
    group = Processes(tmp_path)
    try:
        torque, _ = run_lockstep(group, ros_node, duration_s, stall=(stalled, 400, 0.4))
    finally:
        group.stop_all()
    offline = run_closed_loop(load_config(CONFIG_DIR), "average", duration_s=duration_s)
    n = int(duration_s * 1000)
    graph_torque = np.array([torque.messages[k].hip_torque_nm for k in range(n)])
    np.testing.assert_allclose(graph_torque, offline.series["torque"][:n], rtol=0, atol=1e-6)
