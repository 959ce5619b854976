"""rig_check end to end: the emulator healthy and with each rig fault, the real firmware.

The emulator runs in host lockstep (``--host-lockstep 0.03``): its clock,
the frames' ``t_us``, is held for the host's answers, so every time the
check judges (it judges on the Arduino's clock only) is the same on a
loaded machine. Each fault is switched on over the control socket before
the check starts; the table must fail exactly that fault's line and
``rig_check`` exit 1. The healthy emulator and the Uno build of the
firmware under simavr (``arduino_simavr --host-lockstep 0.05``: its clock,
the simulated AVR's, held for the host's answers as in
tests/test_graph_simavr.py) must pass every line and exit 0. The Ctrl-C test
holds the tool in a direction test it cannot finish (1 pA off the centre,
10 minutes long) and waits for states (the check announced, the valve active),
never for a time. Every wait is a bound on progress. Judgments on
scripted frames: src/hipwalk_driver/test/test_rig_check.py.
"""
from __future__ import annotations

import json
import signal
import socket
import subprocess

import pytest
import serial

from graph import executable, read_json_lines, wait_until
from test_firmware_avr import build_board, harness_built  # noqa: F401 (fixture)

#: Wall-clock bound of one whole check (about 10 s on a quiet machine).
RUN_TIMEOUT_S = 300.0
SENSORS = ("chamber_1_pressure", "chamber_2_pressure", "piston_position", "knee_angle")


def lines_of(n_legs: int) -> list[str]:
    """The lines of an ``n_legs`` table, in order."""
    legs = range(n_legs)
    return (["link"] + [f"sensor leg{leg} {name}" for leg in legs for name in SENSORS]
            + ["sample rate", "sample jitter", "frames lost"]
            + [f"{check} leg{leg}" for check in ("watchdog", "e-stop latch", "valve direction")
               for leg in legs])


#: The lines of a one-leg table, in order.
LINES = lines_of(1)


def table(output: str) -> dict[str, str]:
    """check -> PASS/FAIL, from the printed table (columns as its dashed line marks them)."""
    rows = output.splitlines()
    dashes = next(i for i, row in enumerate(rows) if row.startswith("---"))
    width = rows[dashes].index("  ")
    result = {}
    for row in rows[dashes + 1:]:
        if not row.endswith(("PASS", "FAIL")):
            break
        result[row[:width].strip()] = row[-4:]
    return result


def rig_check(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(executable("hipwalk_driver", "rig_check")), *args],
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_S)


def start_emulator(processes, tmp_path, fault: str | None = None):
    link, control = tmp_path / "arduino", tmp_path / "control.sock"
    emulator = processes.start("hipwalk_driver", "arduino_emulator", "--link", str(link),
                               "--control", str(control), "--events",
                               str(tmp_path / "events.jsonl"), "--host-lockstep", "0.03")
    wait_until(lambda: "Ctrl-C to stop" in processes.output("arduino_emulator"), 120.0,
               what="the emulator running")
    if fault:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            sock.sendto(fault.encode(), str(control))
        wait_until(lambda: any(json.loads(line).get("command") == fault for line in
                               (tmp_path / "events.jsonl").read_text().splitlines()),
                   30.0, what=f"the fault {fault!r} switched on")
    return emulator, link


def test_a_healthy_emulator_passes_every_line(processes, tmp_path):
    emulator, link = start_emulator(processes, tmp_path)
    result = rig_check("--port", str(link))
    print(result.stdout)
    assert result.returncode == 0, result.stdout + result.stderr
    assert list(table(result.stdout)) == LINES
    assert set(table(result.stdout).values()) == {"PASS"}
    assert "PASS: 11 of 11" in result.stdout
    # The valves were left safe: the last transition of the leg is to its safe state.
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    valve = [e for e in events if e.get("event") in ("safe", "active")]
    assert valve and valve[-1]["event"] == "safe" and valve[-1]["reason"] == "disabled"
    assert emulator.poll() is None


@pytest.mark.parametrize("fault, failing", [
    ("sensor 0 knee_angle 0", "sensor leg0 knee_angle"),             # a dead input
    ("sensor 0 chamber_1_pressure 1023", "sensor leg0 chamber_1_pressure"),  # saturated
    ("slow 2", "sample rate"),
    ("jitter 300", "sample jitter"),
    ("drop 0.05", "frames lost"),
    ("watchdog late 5", "watchdog leg0"),
    ("watchdog never", "watchdog leg0"),
    ("reversed 0", "valve direction leg0"),
    ("estop unlatched", "e-stop latch leg0"),
])
def test_each_rig_fault_fails_exactly_its_line(processes, tmp_path, fault, failing):
    _, link = start_emulator(processes, tmp_path, fault)
    result = rig_check("--port", str(link))
    print(result.stdout)
    assert result.returncode == 1, result.stdout + result.stderr
    lines = table(result.stdout)
    assert list(lines) == LINES
    assert [check for check, verdict in lines.items() if verdict == "FAIL"] == [failing], \
        result.stdout
    assert f"(failed: {failing})" in result.stdout


@pytest.mark.parametrize("board, n_legs", [("uno", 1), ("mega", 2)])
def test_the_real_firmware_under_simavr_passes_every_line(processes, harness_built,  # noqa: F811
                                                          tmp_path, board, n_legs):
    build_board(board)
    link = tmp_path / "avr"
    processes.start("hipwalk_driver", "arduino_simavr", "--board", board, "--link", str(link),
                    "--host-lockstep", "0.05")
    wait_until(lambda: "Ctrl-C to stop" in processes.output("arduino_simavr"), RUN_TIMEOUT_S,
               what="the simulated Arduino running")
    result = rig_check("--port", str(link), "--legs", str(n_legs))
    print(result.stdout)
    assert result.returncode == 0, result.stdout + result.stderr
    assert list(table(result.stdout)) == lines_of(n_legs)
    assert set(table(result.stdout).values()) == {"PASS"}


#: Starts a command with SIGINT ignored, as a background job of a script or CI runner
#: starts (a non-interactive shell's ``tool &``): Python then installs no Ctrl-C handler.
SIGINT_IGNORED = ("sh", "-c", 'trap "" INT; exec "$0" "$@"')


@pytest.mark.parametrize("prefix", [(), SIGINT_IGNORED], ids=["from-a-terminal", "sigint-ignored"])
def test_ctrl_c_leaves_every_valve_safe(processes, tmp_path, prefix):
    _, link = start_emulator(processes, tmp_path)
    events = tmp_path / "events.jsonl"
    # A direction test that cannot end before the Ctrl-C: 1 pA off the centre (the piston
    # stays), no travel bound reached, 10 minutes of the Arduino's clock. The
    # valve is enabled and commanded every period, so only the tool can make it safe.
    held = tmp_path / "held.yaml"
    held.write_text("/**:\n  ros__parameters:\n    rig_check:\n      valve_step_a: 1.0e-12\n"
                    "      valve_travel_m: 1.0\n      valve_time_max_s: 600.0\n")

    def valve_events() -> list[dict]:
        return [e for e in read_json_lines(events)
                if e.get("event") in ("safe", "active")]

    check = processes.start("hipwalk_driver", "rig_check", "--port", str(link),
                            "--params-file", str(held), prefix=prefix)
    wait_until(lambda: check.poll() is not None
               or ("rig_check: checking valve direction" in processes.output("rig_check")
                   and valve_events()[-1]["event"] == "active"), RUN_TIMEOUT_S,
               what="rig_check driving a valve in its direction test")
    assert check.poll() is None, processes.output("rig_check")
    check.send_signal(signal.SIGINT)
    assert check.wait(timeout=RUN_TIMEOUT_S) == 1
    output = processes.output("rig_check")
    assert "interrupted; every valve was sent to its safe state" in output
    assert "Traceback" not in output
    wait_until(lambda: valve_events()[-1]["event"] == "safe", RUN_TIMEOUT_S, what="the valve safe")
    # Disabled by the tool's last command, not left to the watchdog.
    assert valve_events()[-1]["reason"] == "disabled", valve_events()[-3:]


def test_bad_input_and_a_missing_or_busy_port_are_refused_in_one_line(processes, tmp_path):
    def refused(result: subprocess.CompletedProcess, text: str) -> None:
        assert result.returncode == 2, result.stdout + result.stderr
        assert len(result.stderr.strip().splitlines()) == 1 and text in result.stderr, \
            result.stderr
        assert "Traceback" not in result.stderr

    refused(rig_check("--port", str(tmp_path / "nothing")), "is not there")
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    driver:\n      watchdog_ms: 500\n")
    refused(rig_check("--port", str(tmp_path / "nothing"), "--params-file", str(bad)),
            "watchdog_ms must be <= 50")
    refused(rig_check("--params-file", str(tmp_path / "missing.yaml")), "no such file")
    _, link = start_emulator(processes, tmp_path)
    with serial.Serial(str(link), 1_000_000, exclusive=True):  # as the driver holds it
        refused(rig_check("--port", str(link)), "is busy")
