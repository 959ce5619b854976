"""``flash`` and the firmware's identity check, without a board.

Debian's avrdude 7.1 has no dry-run programmer, so a fake ``avrdude`` first
on PATH records its command line and the hex file it was given (and checks
that file is well-formed Intel HEX); the board behind the port is the real
binary under simavr (``arduino_simavr``), which answers the identity request
as a board would after the upload. The driver's side of the check
(:class:`hipwalk_driver.core.link.SerialLink`) runs against the same binary: the
build it was told to expect is taken, another one refused with the valve
never leaving mid-scale on the simulated SPI bus.
"""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import threading
import tty
from pathlib import Path

import pytest

from graph import ROOT, read_json_lines, wait_until

FIRMWARE = ROOT / "firmware"
BUILD = ROOT / "build" / "firmware"

FAKE_AVRDUDE = """#!{python}
import json, os, sys
args = sys.argv[1:]
hex_path = args[args.index("-U") + 1].split(":", 2)[2].rsplit(":", 1)[0]
data = open(hex_path, "rb").read()
lines = data.decode().split()
for line in lines:  # Intel HEX: ':' + count, address, type, data, checksum (sum 0 mod 256)
    record = bytes.fromhex(line[1:])
    assert line[0] == ":" and len(record) == record[0] + 5 and sum(record) % 256 == 0, line
assert lines[-1] == ":00000001FF", "no end-of-file record"
with open(os.environ["FAKE_AVRDUDE_LOG"], "a") as log:
    log.write(json.dumps({{"argv": args, "hex": data.hex()}}) + "\\n")
if os.environ.get("FAKE_AVRDUDE_FAIL"):
    print("avrdude error: programmer is not responding", file=sys.stderr)
    print("avrdude done.  Thank you.", file=sys.stderr)
    sys.exit(1)
"""


@pytest.fixture(scope="module")
def built() -> dict[str, int]:
    """Both boards and the simavr harness built; the build identity of each board."""
    from hipwalk_driver.core.identity import read_build_id

    result = subprocess.run(["make", "-C", str(FIRMWARE), f"BUILD={BUILD}", "avr", "harness"],
                            capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, (result.stdout + result.stderr)[-4000:]
    return {board: read_build_id(BUILD / board) for board in ("uno", "mega")}


@pytest.fixture
def avrdude(tmp_path) -> tuple[dict, Path]:
    """A fake avrdude first on PATH: (the environment for flash, its log)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    script = bin_dir / "avrdude"
    script.write_text(FAKE_AVRDUDE.format(python=sys.executable))
    script.chmod(0o755)
    log = tmp_path / "avrdude.jsonl"
    return {"PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}", "FAKE_AVRDUDE_LOG": str(log)}, log


def calls(log: Path) -> list[dict]:
    return read_json_lines(log)


def flash(processes, env: dict, *args: str, label: str = "flash") -> tuple[int, str]:
    process = processes.start("hipwalk_driver", "flash", *args, label=label, env=env)
    code = process.wait(timeout=900)
    return code, processes.output(label)


def output_lines(output: str) -> list[str]:
    return [line for line in output.splitlines()[1:] if line.strip()]  # (after the log header)


def expected_command(mcu: str, programmer: str, port: str, board: str) -> list[str]:
    return ["-p", mcu, "-c", programmer, "-P", port, "-b", "115200", "-D",
            "-U", f"flash:w:{BUILD / board / 'hipwalk_arduino.hex'}:i"]


def simavr(processes, tmp_path: Path, board: str) -> Path:
    link = tmp_path / f"avr_{board}"
    processes.start("hipwalk_driver", "arduino_simavr", "--board", board, "--link", str(link),
                    label=f"simavr_{board}")
    wait_until(link.exists, 120.0, what=f"the {board} binary under simavr")
    return link


def test_flash_uploads_the_build_and_takes_the_identity_of_the_binary_just_built(
        built, avrdude, processes, tmp_path):
    env, log = avrdude
    port = simavr(processes, tmp_path, "uno")
    code, output = flash(processes, env, "--board", "uno", "--port", str(port))
    assert code == 0, output
    (call,) = calls(log)
    assert call["argv"] == expected_command("atmega328p", "arduino", str(port), "uno")
    assert bytes.fromhex(call["hex"]) == (BUILD / "uno" / "hipwalk_arduino.hex").read_bytes()
    (line,) = output_lines(output)
    build_id = f"{built['uno']:016x}"
    assert line == (f"flash: uno on {port}: protocol version 1, atmega328p, 1 leg(s), build "
                    f"{build_id} (driver.firmware_build_id: {build_id})"), output


def test_flash_refuses_a_board_answering_with_another_firmware_in_one_line(
        built, avrdude, processes, tmp_path):
    env, log = avrdude
    port = simavr(processes, tmp_path, "uno")  # the Uno's binary answers a Mega upload
    code, output = flash(processes, env, "--board", "mega", "--port", str(port))
    assert code == 2, output
    (call,) = calls(log)
    assert call["argv"] == expected_command("atmega2560", "wiring", str(port), "mega")
    assert bytes.fromhex(call["hex"]) == (BUILD / "mega" / "hipwalk_arduino.hex").read_bytes()
    assert output_lines(output) == ["flash: refused the firmware: the firmware was built for "
                                    "atmega328p, expected atmega2560"], output


def test_flash_refuses_a_missing_port_an_unknown_board_and_an_avrdude_failure_in_one_line(
        built, avrdude, processes, tmp_path):
    env, log = avrdude
    code, output = flash(processes, env, "--board", "uno", "--port", str(tmp_path / "none"),
                         label="missing")
    assert (code, output_lines(output)) == (2, [f"flash: port {tmp_path / 'none'} is not there "
                                                f"(is the Arduino plugged in?)"])
    code, output = flash(processes, env, "--board", "leonardo", "--port", "/dev/null",
                         label="board")
    assert (code, output_lines(output)) == (2, ["flash: unknown board 'leonardo': one of mega, "
                                                "uno"])
    code, output = flash(processes, env, "--port", "/dev/null", label="no_board")
    assert code == 2 and len(output_lines(output)) == 1, output
    assert not calls(log), "avrdude ran for a refused request"
    master, slave = os.openpty()
    try:
        code, output = flash(processes, {**env, "FAKE_AVRDUDE_FAIL": "1"}, "--board", "uno",
                             "--port", os.ttyname(slave), label="avrdude")
    finally:
        os.close(master)
        os.close(slave)
    assert (code, output_lines(output)) == (2, ["flash: avrdude failed (exit 1): avrdude error: "
                                                "programmer is not responding"])
    assert len(calls(log)) == 1


def test_flash_refuses_a_port_where_no_firmware_answers(built, avrdude, processes, tmp_path):
    env, _ = avrdude
    master, slave = os.openpty()
    tty.setraw(slave)
    port = os.ttyname(slave)
    try:
        code, output = flash(processes, env, "--board", "uno", "--port", port, "--no-upload")
    finally:
        os.close(master)
        os.close(slave)
    assert code == 2, output
    (line,) = output_lines(output)
    assert line.startswith(f"flash: no identity frame from {port} within 3 s"), line


# --- The driver's link against the real binary -----------------------------------------

class LinkOnSimavr:
    """The Uno's binary under simavr (this process) and a SerialLink on its pty."""

    def __init__(self, tmp_path: Path, firmware_build_id: str) -> None:
        from hipwalk_control.core.config import load_config
        from source_tree import CONFIG_DIR, DRIVER_FILE
        from hipwalk_driver.core.calibration import load_driver_config
        from hipwalk_driver.core.link import SerialLink
        from hipwalk_driver.core.simavr import SimavrArduino

        config = load_config(CONFIG_DIR)
        self.arduino = SimavrArduino(config, load_driver_config(DRIVER_FILE), board="uno", build=BUILD,
                                     link=tmp_path / "avr")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.arduino.run,
                                        kwargs={"stop": self._stop.is_set}, daemon=True)
        self._thread.start()
        driver = dataclasses.replace(load_driver_config(DRIVER_FILE), port=str(tmp_path / "avr"),
                                     firmware_build_id=firmware_build_id)
        self.samples = []
        self.logs = []
        self.link = SerialLink(driver, 1, self.arduino.period_us, [config.actuator.valve_current_center_a],
                               self.samples.append,
                               log=lambda level, message: self.logs.append((level, message)))
        self.link.start()

    def close(self) -> None:
        self.link.stop()
        self._stop.set()
        self._thread.join(timeout=30)
        self.arduino.close()


def test_the_link_takes_the_build_it_expects_from_the_real_binary(built, tmp_path):
    from hipwalk_driver.core.link_status import LinkState

    rig = LinkOnSimavr(tmp_path, f"{built['uno']:016x}")
    try:
        wait_until(lambda: len(rig.samples) >= 50, 120.0, what="samples through the link")
        assert rig.link.state == LinkState.STREAMING
        assert rig.link.identity.build_id == built["uno"] and rig.link.counters.configs_sent >= 1
    finally:
        rig.close()


def test_the_link_refuses_another_build_and_the_valve_stays_at_mid_scale(built, tmp_path):
    from hipwalk_driver.core.link_diagnosis import ERROR, diagnose
    from hipwalk_driver.core.link_status import LinkState

    expected = built["uno"] ^ 1
    rig = LinkOnSimavr(tmp_path, f"{expected:016x}")
    try:
        wait_until(lambda: rig.link.state == LinkState.REFUSED, 120.0, what="the refusal")
        before = rig.arduino.counters.periods
        wait_until(lambda: rig.arduino.counters.periods > before + 200, 120.0,
                   what="200 more periods of the binary")
        assert rig.link.command(0, 0.014, True, 0) == "unidentified"
        wait_until(lambda: rig.arduino.counters.periods > before + 300, 120.0,
                   what="100 more periods")
        assert not rig.samples and rig.link.counters.configs_sent == 0
        assert rig.link.counters.commands_sent == 0 and rig.link.counters.unidentified_frames > 0
        # On the simulated SPI bus: mid-scale (spool centred) only, the firmware never configured.
        assert {w.counts for w in rig.arduino.dac_writes} == {2048}
        # Nothing but identity requests reached the AVR (6 bytes each).
        assert rig.arduino.harness.state.rx_bytes % 6 == 0
        reason = (f"the firmware is build {built['uno']:016x}, expected build {expected:016x}")
        assert rig.link.identity_refusal == reason
        (report, _) = diagnose(rig.link.snapshot(), None, rig.link.config, ["hip"], True)
        assert report.level == ERROR and reason in report.message, report.message
        assert [m for level, m in rig.logs if level == "error" and reason in m]
    finally:
        rig.close()
