"""``flash``: build the firmware for a board, upload it with avrdude, check its identity.

::

    flash --board uno --port /dev/ttyACM0

1. builds the sketch with the firmware Makefile (``make -C firmware
   BUILD=build/firmware avr-<board>``), which also writes the build identity
   (``build/firmware/<board>/hipwalk_build_id.h``);
2. uploads ``hipwalk_arduino.hex`` with Debian's avrdude through the board's
   bootloader, with the programmer, MCU and baud rate of the Arduino core's
   boards.txt (the file arduino-mk builds from): the Uno's ``arduino``
   (STK500 v1) and the Mega 2560's ``wiring`` (STK500 v2), both at 115200;
3. opens the port at ``driver.baud`` and waits, at most
   ``driver.identity_timeout_ms``, for the firmware's identity frame
   (asking for it every :data:`hipwalk_driver.core.link.IDENTIFY_RETRY_S`), and
   refuses it unless it is this host's protocol version, the board's MCU and
   leg count, and the build identity just built (docs/PROTOCOL.md,
   "Identity").

A missing port, an unknown board, a failed build, an avrdude failure (its
own last error line), no identity or a refused one: one line on stderr,
exit 2. Success: one line with the identity on stdout (the build identity
to set as ``driver.firmware_build_id``), exit 0. ``--no-upload`` skips step
2 (check a board flashed before against this build).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import serial

from hipwalk_control.core import cli
from hipwalk_control.core.params import ConfigError
from hipwalk_driver.core import codec, identity
from hipwalk_driver.tools.port_access import Refused, require_port
from hipwalk_control.ros.config_location import config_dir, config_file
from hipwalk_driver.core.calibration import DRIVER_FILE, load_driver_config
from hipwalk_driver.core.link import IDENTIFY_RETRY_S
from hipwalk_driver.core.simavr import BOARDS, WORKSPACE, default_build

#: The Arduino core's board definitions (Debian's arduino-core-avr), as arduino-mk reads them.
BOARDS_TXT = Path("/usr/share/arduino/hardware/arduino/avr/boards.txt")
#: Key prefix of each board in boards.txt (a CPU menu entry overrides the board's own keys).
BOARDS_TXT_PREFIX = {"uno": ("uno.",), "mega": ("mega.menu.cpu.atmega2560.", "mega.")}
FIRMWARE = WORKSPACE / "firmware"
#: Bounds on the build and on avrdude (s): a hung tool is refused, not waited for forever.
BUILD_TIMEOUT_S = 600.0
UPLOAD_TIMEOUT_S = 300.0


@dataclass(frozen=True)
class Upload:
    """How avrdude talks to a board's bootloader (boards.txt ``build.mcu``, ``upload.*``)."""

    mcu: str
    protocol: str
    speed_baud: int


def upload_settings(board: str, boards_txt: Path = BOARDS_TXT) -> Upload:
    """The avrdude settings of ``board`` from the Arduino core's boards.txt.

    Raises
    ------
    Refused
        boards.txt is missing or lacks a key (arduino-core-avr not installed).
    """
    try:
        text = boards_txt.read_text(encoding="utf-8")
    except OSError as exc:
        raise Refused(f"cannot read {boards_txt} ({exc.strerror}): scripts/setup.sh installs "
                      f"arduino-core-avr") from exc
    values = {}
    for line in text.splitlines():
        key, _, value = line.partition("=")
        values[key.strip()] = value.strip()

    def value(key: str) -> str:
        for prefix in BOARDS_TXT_PREFIX[board]:
            if prefix + key in values:
                return values[prefix + key]
        raise Refused(f"{boards_txt} has no {key} for the {board}")

    return Upload(value("build.mcu"), value("upload.protocol"), int(value("upload.speed")))


def avrdude_command(upload: Upload, port: str, hex_file: Path) -> list[str]:
    """The avrdude command line that writes ``hex_file`` through the bootloader on ``port``.

    ``-D``: no chip erase (a bootloader erases each page as it writes it, and
    the Mega's cannot erase the chip), as the Arduino IDE uploads.
    """
    return ["avrdude", "-p", upload.mcu, "-c", upload.protocol, "-P", port,
            "-b", str(upload.speed_baud), "-D", "-U", f"flash:w:{hex_file}:i"]


def last_error_line(output: str) -> str:
    """The line of a tool's output that says what failed (its last error, else its last line)."""
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    errors = [line for line in lines if "error" in line.lower()]
    return (errors or lines or ["no output"])[-1]


def build(board: str, build_dir: Path) -> Path:
    """``make -C firmware BUILD=build_dir avr-<board>``; returns the board's build folder."""
    try:
        result = subprocess.run(["make", "-C", str(FIRMWARE), f"BUILD={build_dir}",
                                 f"avr-{board}"], capture_output=True, text=True,
                                timeout=BUILD_TIMEOUT_S)
    except FileNotFoundError as exc:
        raise Refused("make is not installed") from exc
    except subprocess.TimeoutExpired as exc:
        raise Refused(f"the {board} build took more than {BUILD_TIMEOUT_S:g} s") from exc
    if result.returncode != 0:
        raise Refused(f"the {board} build failed: {last_error_line(result.stdout + result.stderr)}")
    return build_dir / board


def upload(command: list[str]) -> None:
    """Run avrdude; :class:`Refused` with its own last error line if it fails."""
    try:
        result = subprocess.run(command, capture_output=True, text=True, timeout=UPLOAD_TIMEOUT_S)
    except FileNotFoundError as exc:
        raise Refused("avrdude is not installed: scripts/setup.sh installs it "
                      "(requirements/debian.txt)") from exc
    except subprocess.TimeoutExpired as exc:
        raise Refused(f"avrdude took more than {UPLOAD_TIMEOUT_S:g} s") from exc
    if result.returncode != 0:
        raise Refused(f"avrdude failed (exit {result.returncode}): "
                      f"{last_error_line(result.stdout + result.stderr)}")


def wait_for_identity(port: str, baud: int, timeout_s: float) -> codec.IdentityFrame:
    """Open ``port`` and wait at most ``timeout_s`` for the firmware's identity frame.

    The request is sent at once and every :data:`IDENTIFY_RETRY_S`: the
    firmware sends its identity at boot (opening the port resets an Uno),
    and answers a request at any time.

    Raises
    ------
    Refused
        The port cannot be opened, or no identity frame came in time.
    """
    try:
        link = serial.Serial(port=port, baudrate=baud, timeout=0.02, write_timeout=0.5,
                             exclusive=True)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise Refused(f"cannot open {port}: {exc}") from exc
    decoder = codec.FrameDecoder()
    request = codec.encode(codec.IdentifyFrame())
    deadline = time.monotonic() + timeout_s
    asked_at = None
    try:
        while time.monotonic() < deadline:
            now = time.monotonic()
            if asked_at is None or now - asked_at >= IDENTIFY_RETRY_S:
                link.write(request)
                asked_at = now
            for frame in decoder.feed(link.read(4096)):
                if isinstance(frame, codec.IdentityFrame):
                    return frame
    except (serial.SerialException, OSError) as exc:
        raise Refused(f"{port} failed while waiting for the identity: {exc}") from exc
    finally:
        link.close()
    raise Refused(f"no identity frame from {port} within {timeout_s:g} s (the board does not "
                  f"answer, or runs a firmware without the identity frame)")


def check(board: str, found: codec.IdentityFrame, build_id: int) -> None:
    """:class:`Refused` unless ``found`` is this host's protocol, ``board`` and ``build_id``."""
    mcu, legs, _ = BOARDS[board]
    board_code = {name: code for code, name in codec.BOARD_NAMES.items()}[mcu]
    reason = identity.refusal(found, n_legs=legs, build_id=build_id, board=board_code)
    if reason:
        raise Refused(f"refused the firmware: {reason}")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = cli.ArgumentParser(prog="flash", description=(
        "Build the hipwalk firmware for a board, upload it with avrdude and check the "
        "identity it reports (protocol version, board, legs, build)."))
    parser.add_argument("--board", required=True, help=f"one of {', '.join(sorted(BOARDS))}")
    parser.add_argument("--port", required=True, help="the board's serial port (e.g. /dev/ttyACM0)")
    parser.add_argument("--build", type=Path, default=None,
                        help=f"build folder of the firmware Makefile (default {default_build()})")
    parser.add_argument("--driver-config", default=None,
                        help="driver.yaml for driver.baud and driver.identity_timeout_ms "
                             "(default: the installed one)")
    parser.add_argument("--no-upload", action="store_true",
                        help="build and check the identity only (a board flashed before)")
    return parser.parse_args(argv)


def run(options: argparse.Namespace) -> str:
    """Every step of ``flash``; returns the success line, raises :class:`Refused`."""
    if options.board not in BOARDS:
        raise Refused(f"unknown board {options.board!r}: one of {', '.join(sorted(BOARDS))}")
    require_port(options.port)
    try:
        driver = load_driver_config(config_file(DRIVER_FILE, options.driver_config),
                                    schema_dir=config_dir())
    except ConfigError as exc:
        raise Refused(str(exc)) from exc
    settings = upload_settings(options.board)
    build_dir = (options.build or default_build()).resolve()
    board_build = build(options.board, build_dir)
    hex_file = board_build / "hipwalk_arduino.hex"
    try:
        build_id = identity.read_build_id(board_build)
    except (OSError, ValueError) as exc:
        raise Refused(f"no build identity in {board_build}: {exc}") from exc
    if not options.no_upload:
        upload(avrdude_command(settings, options.port, hex_file))
    found = wait_for_identity(options.port, driver.baud, driver.identity_timeout_ms * 1e-3)
    check(options.board, found, build_id)
    return (f"flash: {options.board} on {options.port}: {identity.describe(found)} "
            f"(driver.firmware_build_id: {identity.format_build_id(build_id)})")


def main(argv: list[str] | None = None) -> int:
    options = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        print(run(options), flush=True)
    except Refused as exc:
        print(f"flash: {exc}", file=sys.stderr, flush=True)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
