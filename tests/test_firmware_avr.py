"""The firmware on its real targets: avr-gcc builds for the Uno and the Mega 2560.

The sketch is built with Debian's arduino-mk (firmware/arduino.mk, through
firmware/Makefile's ``avr`` target) into build/firmware/<board>; the build
fails this test if it does not compile, if the sketch's own sources warn, or
if flash or RAM use exceeds 90 % of what the board offers (boards.txt's
upload.maximum_size, i.e. the flash without the bootloader, and
maximum_data_size). The sizes are printed (``pytest -s``).
"""
from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

from graph import ROOT

FIRMWARE = ROOT / "firmware"
BUILD = ROOT / "build" / "firmware"
BOARDS_TXT = Path("/usr/share/arduino/hardware/arduino/avr/boards.txt")
LIMIT = 0.90


@dataclass(frozen=True)
class Board:
    name: str           # build folder and make target suffix
    mcu: str
    boards_prefix: str  # key prefix in boards.txt
    legs: int


BOARDS = {"uno": Board("uno", "atmega328p", "uno.", 1),
          "mega": Board("mega", "atmega2560", "mega.menu.cpu.atmega2560.", 2)}


def board_limits(board: Board) -> tuple[int, int]:
    """(flash, RAM) bytes the board offers, from the Arduino core's boards.txt."""
    values = {}
    for line in BOARDS_TXT.read_text().splitlines():
        key, _, value = line.partition("=")
        values[key.strip()] = value.strip()

    def value(key: str) -> int:  # a CPU menu entry overrides the board's own
        return int(values.get(board.boards_prefix + key) or values[board.name + "." + key])

    return value("upload.maximum_size"), value("upload.maximum_data_size")


def section_sizes(elf: Path) -> dict[str, int]:
    out = subprocess.run(["avr-size", "-A", str(elf)], capture_output=True, text=True,
                         check=True, timeout=30).stdout
    sizes = {}
    for line in out.splitlines():
        match = re.match(r"^(\.\w+)\s+(\d+)\s+\d+", line)
        if match:
            sizes[match.group(1)] = int(match.group(2))
    return sizes


def build_board(name: str) -> tuple[Path, str]:
    """Build one board (incremental); returns its .elf and the build log."""
    if shutil.which("avr-gcc") is None or not Path("/usr/share/arduino/Arduino.mk").exists():
        pytest.fail("gcc-avr and arduino-mk are missing: scripts/setup.sh installs them")
    result = subprocess.run(["make", "-C", str(FIRMWARE), f"BUILD={BUILD}", f"avr-{name}"],
                            capture_output=True, text=True, timeout=600)
    log = result.stdout + result.stderr
    assert result.returncode == 0, f"the {name} build failed:\n{log[-4000:]}"
    return BUILD / name / "hipwalk_arduino.elf", log


@pytest.fixture(scope="module", params=sorted(BOARDS))
def built(request) -> tuple[Board, Path, str]:
    board = BOARDS[request.param]
    elf, log = build_board(board.name)
    return board, elf, log


def test_the_sketch_builds_within_90_percent_of_the_chip(built):
    board, elf, log = built
    assert elf.exists() and elf.with_suffix(".hex").exists()
    own = [line for line in log.splitlines()
           if "warning" in line and ("hipwalk_arduino.ino" in line or "hipwalk_protocol.h" in line)]
    assert not own, "\n".join(own)
    sizes = section_sizes(elf)
    flash = sizes.get(".text", 0) + sizes.get(".data", 0)
    ram = sizes.get(".data", 0) + sizes.get(".bss", 0) + sizes.get(".noinit", 0)
    flash_max, ram_max = board_limits(board)
    print(f"\n{board.name} ({board.mcu}, {board.legs} leg(s)): flash {flash} of {flash_max} bytes "
          f"({100 * flash / flash_max:.1f} %), static RAM {ram} of {ram_max} bytes "
          f"({100 * ram / ram_max:.1f} %)")
    assert flash > 0 and ram > 0
    assert flash <= LIMIT * flash_max, f"flash {flash} B > 90 % of {flash_max} B"
    assert ram <= LIMIT * ram_max, f"RAM {ram} B > 90 % of {ram_max} B"


def test_the_build_stays_out_of_the_source_tree(built):
    tracked = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--ignored",
                              "--", "firmware"], capture_output=True, text=True, timeout=30)
    assert tracked.returncode == 0
    assert "build-" not in tracked.stdout and ".elf" not in tracked.stdout, tracked.stdout
