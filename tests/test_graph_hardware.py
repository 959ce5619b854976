"""bringup --hardware: the driver on a serial port instead of the sim.

The port is the Arduino emulator's pty (hipwalk_driver's ``arduino_emulator``:
the firmware's protocol, the plant behind it, on the wall clock). bringup
must start the driver, run the controllers on the Arduino's clock (no sim
time), end the run when the driver reaches the duration, and print metrics
whose time axis starts at the first sample, although the Arduino's sequence
counts from its own reset.
"""
from __future__ import annotations

import re
import subprocess

from graph import wait_until
from hipwalk_control.ros.install_paths import executable


def _metric(output: str, label: str) -> float:
    match = re.search(rf"^\| {re.escape(label)}[^|]* \| ([^|]+) \|$", output, re.MULTILINE)
    assert match, f"no row {label!r} in:\n{output}"
    return float(match.group(1))


def run_hardware_bringup(processes, port, timeout_s: float) -> tuple[str, subprocess.Popen]:
    """``bringup --hardware --port PORT`` for 3 s (1 s settling); its output and process."""
    bringup = processes.start("hipwalk_bringup", "bringup", "--hardware", "--port", str(port),
                              "--duration", "3", "--settle", "1", "--quiet")
    wait_until(lambda: bringup.poll() is not None, timeout_s, what="bringup to finish")
    output = processes.output("bringup")
    assert bringup.returncode == 0, output
    assert "Traceback" not in output
    assert "bringup: 1 leg(s), gait average, hardware, 3 s" in output
    assert "duration 3 s reached" in output  # the driver ended the run
    return output, bringup


def test_bringup_runs_the_gait_on_the_arduino_and_prints_its_metrics(processes, tmp_path):
    link = tmp_path / "arduino"
    emulator = processes.start("hipwalk_driver", "arduino_emulator", "--link", str(link))
    wait_until(link.is_symlink, 60.0, what="the emulator's pty")
    # The Arduino counts from its reset: let it run a while, so that its sequence
    # numbers are far from 0 when the driver starts.
    wait_until(lambda: "Ctrl-C to stop" in processes.output("arduino_emulator"), 60.0,
               what="the emulator running")
    output, bringup = run_hardware_bringup(processes, link, 240.0)
    # The axis starts at the first sample heard: at most the 3000 samples of 3 s. On the
    # wall clock a loaded machine makes the controllers skip samples (measured here: 1458
    # paired on a quiet machine, 990 with two other jobs running); the loop must run.
    samples = _metric(output, "samples received")
    assert 300 < samples <= 3001, output
    # Untracked the RMS error would be the gait's own, 0.3/sqrt(2) = 0.21 rad; the
    # realtime loop through the serial hop measured 0.031 rad quiet, 0.058 loaded.
    assert _metric(output, "RMS theta1 error after settling") < 0.12, output
    wait_until(lambda: not processes.tree(bringup), 10.0, what="no process left behind")
    assert emulator.poll() is None  # the Arduino is not ours to stop


def test_hardware_mode_refuses_a_missing_port_or_sim_options_before_starting(tmp_path):
    bringup = str(executable("hipwalk_bringup", "bringup"))
    for args, reason in ((["--hardware"], "--hardware needs --port"),
                         (["--hardware", "--port", str(tmp_path / "none")], "no such device"),
                         (["--hardware", "--port", "/dev/null", "--timing", "realtime"],
                          "--timing is the sim's"),
                         (["--port", "/dev/null"], "--port needs --hardware")):
        result = subprocess.run([bringup, *args], capture_output=True, text=True, timeout=60)
        assert result.returncode == 2, (args, result.stderr)
        assert reason in result.stderr, result.stderr


def test_the_gait_ramps_up_on_the_rig_and_down_again_before_the_estop(processes, ros_node,
                                                                     tmp_path):
    """--ramp 1: theta1d grows from 0 over 1 s; Ctrl-C brings it back to 0, then the e-stop.

    The emulator holds its clock for the host (--host-lockstep): the ramps run on the
    Arduino's clock (the samples' stamps), whatever the machine's load. The run is
    judged from its bag (the recorder is stopped last, after the e-stop): a listener
    in this process only says when 2.6 s of the gait have gone, and leaves before the
    stop, since a reader that lags on a loaded machine is not owed the run's tail (the
    controllers wait for their readers' acknowledgement for 1 s when they stop).
    """
    import math
    import os
    import signal

    from hipwalk_bringup.ros import bag_reader
    from hipwalk_control.core.stamps import stamp_ns
    from hipwalk_control.ros import topics
    from hipwalk_msgs.msg import HipTorque

    link = tmp_path / "arduino"
    processes.start("hipwalk_driver", "arduino_emulator", "--link", str(link),
                    "--host-lockstep", "0.03")
    wait_until(link.is_symlink, 60.0, what="the emulator's pty")
    stamps_ns: list[int] = []  # the first and the newest stamp heard (O(1) per message)

    def heard(msg) -> None:
        stamp = stamp_ns(msg.header.stamp)
        if not stamps_ns:
            stamps_ns[:] = [stamp, stamp]
        stamps_ns[1] = max(stamps_ns[1], stamp)

    listener = ros_node.create_subscription(HipTorque, "/hip/torque", heard,
                                            topics.LISTENER_QOS)
    bringup = processes.start("hipwalk_bringup", "bringup", "--hardware", "--port", str(link),
                              "--ramp", "1", "--quiet", "--record", str(tmp_path),
                              "--bag-name", "ramps")
    wait_until(lambda: bool(stamps_ns) and stamps_ns[1] - stamps_ns[0] > 2.6e9, 180.0,
               ros_node.spin_once, "2.6 s of the gait", lambda: processes.tails("bringup"))
    os.kill(bringup.pid, signal.SIGINT)
    ros_node.destroy_subscription(listener)
    wait_until(lambda: bringup.poll() is not None, 60.0, what="bringup to stop",
               explain=lambda: processes.tails("bringup"))
    output = processes.output("bringup")
    assert bringup.returncode == 0, output
    assert "ramping the gait down over 1 s" in output, output
    # bringup heard the gait at rest in the samples, then sent the e-stop.
    assert (output.index("ramping the gait down") < output.index("bringup: the gait is at rest")
            < output.index("/estop")), output
    torques = bag_reader.read_bag(tmp_path / "ramps", ["/hip/torque"]).topics["/hip/torque"]
    samples = sorted((stamp_ns(m.header.stamp), m.theta1_desired_rad) for m in torques.messages)
    run = [((stamp - samples[0][0]) * 1e-9, value) for stamp, value in samples]
    # The start: from rest (sin 0 = 0, and the ramp's own zero), well below the gait's
    # 0.3 rad for the first 0.3 s (the ramp's scale is 0.16 at 0.3 s: 6u^5 - 15u^4 + 10u^3),
    # the full gait (peaks 0.3 rad at t = 1.5 s and 2.5 s of the average walk) after it.
    assert abs(run[0][1]) < 1e-3, run[:3]
    assert max(abs(value) for t, value in run if t < 0.3) < 0.06
    assert max(abs(value) for t, value in run if 1.0 < t < 2.6) > 0.29
    # The end: every sample of the last 0.05 s before the stop asks for 0 rad (the scale
    # reached 0), and theta1d never jumps (at most A (omega + 1.9/ramp) per ms).
    assert all(value == 0.0 for t, value in run if t > run[-1][0] - 0.05), run[-60:]
    steps = [abs(b[1] - a[1]) for a, b in zip(run, run[1:]) if b[0] - a[0] < 0.0015]
    assert len(steps) > 1000 and max(steps) < 0.3 * (math.pi + 1.9) * 1e-3 * 1.2, max(steps)
