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

from graph import executable, wait_until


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
