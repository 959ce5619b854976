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
from source_tree import DRIVER_FILE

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


# --- The real binary in the loop (simavr) -------------------------------------------

VECTORS = FIRMWARE / "test" / "vectors.txt"


def vector_lines(kind: str) -> list[str]:
    return [line for line in VECTORS.read_text().splitlines() if line.startswith(kind + " ")]


def vector_wire(line: str) -> bytes:
    return bytes.fromhex(line.rsplit("wire=", 1)[1])


class FirmwareOnSimavr:
    """The built binary under simavr (hipwalk_driver.core.simavr) and a host end on its pty."""

    def __init__(self, board: Board, adc_counts: list[int]) -> None:
        import os
        import tty

        from hipwalk_control.core.config import load_config
        from source_tree import CONFIG_DIR
        from hipwalk_driver.core.calibration import load_driver_config
        from hipwalk_driver.core.simavr import SimavrArduino

        self.arduino = SimavrArduino(load_config(CONFIG_DIR), load_driver_config(DRIVER_FILE),
                                     board=board.name,
                                     build=BUILD, adc_source=lambda period: adc_counts)
        self.fd = os.open(self.arduino.harness.pty, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        self.pieces: list[bytes] = []   # every frame received, wire bytes with the delimiter
        self._partial = b""

    def step(self, periods: int = 1) -> None:
        """Run ``periods`` control periods, then read every frame the AVR sent in them."""
        import time

        from hipwalk_driver.core.pty_port import read_available

        for _ in range(periods):
            self.arduino.step()
            deadline = time.monotonic() + 5.0  # the pty thread hands the bytes over
            while len(self.pieces) < self.arduino.harness.state.tx_frames:
                assert time.monotonic() < deadline, "frames sent by the AVR did not reach the pty"
                data = self._partial + read_available(self.fd, 0.05)
                *whole, self._partial = data.split(b"\x00")
                self.pieces.extend(piece + b"\x00" for piece in whole)

    def send(self, wire: bytes) -> None:
        """Write ``wire`` to the pty and wait until simavr's pty thread has taken all of it.

        The thread polls the pty on the wall clock while the AVR runs on its own:
        without the wait, the next periods could run before the bytes are there.
        """
        import os

        before = self.arduino.pending_host_bytes()
        assert os.write(self.fd, wire) == len(wire)
        assert self.arduino.wait_for_host(before + len(wire), 5.0), \
            "simavr's pty thread did not take the bytes"

    def frames(self, start: int = 0) -> list:
        """The sensor frames received (the boot's identity frame is checked on its own)."""
        from hipwalk_driver.core import codec
        return [f for f in self.all_frames(start) if isinstance(f, codec.SensorFrame)]

    def all_frames(self, start: int = 0) -> list:
        from hipwalk_driver.core import codec
        return [codec.decode_frame(piece[:-1]) for piece in self.pieces[start:]]

    def close(self) -> None:
        import os
        os.close(self.fd)
        self.arduino.close()


@pytest.fixture(scope="module")
def harness_built():
    result = subprocess.run(["make", "-C", str(FIRMWARE), f"BUILD={BUILD}", "harness"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return BUILD / "hipwalk_simavr"


def test_the_real_binary_keeps_protocol_timing_and_watchdog(built, harness_built):
    """Frames byte for byte, ADC in, valve out over SPI, cycles used, frame rate, baud, watchdog.

    Lockstep: one control period (16 000 cycles) of the simulated AVR at a
    time. The valve output is read from the simulated SPI bus (MCP4922
    words), never from the firmware's report.
    """
    from hipwalk_driver.core import codec
    from hipwalk_driver.core.simavr import F_CPU_HZ

    board, _, _ = built
    n = board.legs
    sensor = next(codec.from_text(line.split(" wire=")[0]) for line in vector_lines("sensor")
                  if len(codec.from_text(line.split(" wire=")[0]).legs) == n)
    adc = [count for leg in sensor.legs for count in leg]
    rig = FirmwareOnSimavr(board, adc)
    try:
        # 1. Unconfigured: mid-scale on every DAC channel, commands ignored. The identity
        # frame first (setup()), with the build identity the Makefile wrote for this build.
        from hipwalk_driver.core.identity import read_build_id

        rig.step(20)
        identity = codec.IdentityFrame(codec.PROTOCOL_VERSION, {"uno": codec.BOARD_ATMEGA328P,
                                                                "mega": codec.BOARD_ATMEGA2560}[
                                                                    board.name],
                                       n, read_build_id(BUILD / board.name))
        assert rig.all_frames()[0] == identity
        assert all(w.counts == 2048 for w in rig.arduino.dac_writes)
        assert {w.channel for w in rig.arduino.dac_writes} == set(range(n))
        # 2. The shared vectors, as wire bytes: errors and other leg counts refused, ours applied.
        def legs_of(line: str) -> int:
            frame = codec.decode_frame(vector_wire(line)[:-1])
            return len(frame.setpoints) if isinstance(frame, codec.CommandFrame) else len(frame.legs)

        # Counted as refused (rx_errors): malformed frames, sensor frames (the host never sends
        # one), configurations for another leg count. Ignored without counting (both
        # implementations' supervisors): commands for another leg count.
        refused = [vector_wire(line) for line in vector_lines("error") + vector_lines("sensor")
                   + vector_lines("identity")]
        refused += [vector_wire(line) for line in vector_lines("config") if legs_of(line) != n]
        ignored = [vector_wire(line) for line in vector_lines("command") if legs_of(line) != n]
        config_line = next(line for line in vector_lines("config") if legs_of(line) == n)
        config = codec.decode_frame(vector_wire(config_line)[:-1])
        for wire in refused + ignored:
            rig.send(wire)
            rig.step(2)
        # Every identify request (any version) answered with the identity, nothing counted.
        for line in vector_lines("identify"):
            start = len(rig.pieces)
            rig.send(vector_wire(line))
            rig.step(2)
            assert rig.all_frames(start).count(identity) == 1, line
        last = rig.frames()[-1]
        assert last.rx_errors == len(refused), (last, len(refused))
        assert last.cmd_seq == 0 and not last.status & codec.STATUS_CONFIGURED
        assert all(w.counts == 2048 for w in rig.arduino.dac_writes)
        rig.send(vector_wire(config_line))
        rig.step(3)
        last = rig.frames()[-1]
        assert last.rx_errors == len(refused), (last, len(refused))
        assert last.status & codec.STATUS_CONFIGURED and last.safe_mask == (1 << n) - 1
        command_line = next(line for line in vector_lines("command")
                            if len(codec.decode_frame(vector_wire(line)[:-1]).setpoints) == n)
        command = codec.decode_frame(vector_wire(command_line)[:-1])
        rig.send(vector_wire(command_line))
        rig.step(3)
        assert rig.frames()[-1].cmd_seq == command.seq
        for leg in range(n):
            low, high = config.legs[leg][1], config.legs[leg][2]
            if command.enable_mask & command.fresh_mask & (1 << leg):
                assert rig.arduino.dac[leg] == min(max(command.setpoints[leg], low), high)
            else:
                assert rig.arduino.dac[leg] == config.legs[leg][0]
        # 3. Streaming: one command per sensor frame, new set-points every time.
        state0 = rig.arduino.harness.state
        start = len(rig.pieces)
        sent = []
        periods = 100
        heartbeat = command.heartbeat
        for k in range(periods):
            heartbeat = (heartbeat + 1) & 0xFF
            setpoints = tuple(1000 + 7 * k + 100 * leg for leg in range(n))
            frame = codec.CommandFrame(rig.frames()[-1].seq, heartbeat, (1 << n) - 1, (1 << n) - 1,
                                       setpoints)
            rig.send(codec.encode(frame))
            sent.append(frame)
            rig.step()
        state1 = rig.arduino.harness.state
        streamed = rig.frames(start)
        # Python <-> firmware, byte for byte: every frame the binary sent re-encodes identically.
        for piece, frame in zip(rig.pieces, rig.all_frames()):
            assert codec.encode(frame) == piece
        frames = rig.frames()
        assert [f.seq for f in frames] == list(range(len(frames)))
        assert all(f.legs == sensor.legs for f in frames), "ADC counts fed != counts reported"
        overruns = sum(1 for f in streamed if f.status & codec.STATUS_OVERRUN)
        steps = {(b.t_us - a.t_us) & 0xFFFFFFFF for a, b in zip(frames, frames[1:])}
        # Timer1's period, or whole periods skipped (OVERRUN); the stamp is micros() (4 us
        # resolution) in Timer1's ISR, entered late while another ISR (UART, ADC) runs.
        jitter_us = max(min(abs(step - k * 1000) for k in range(1, 50)) for step in steps)
        assert jitter_us <= 20, steps
        applied = {w.counts for w in rig.arduino.dac_writes if w.channel == 0}
        assert {f.setpoints[0] for f in sent[:-2]} <= applied
        assert max(f.cmd_seq for f in streamed) >= sent[-3].seq
        seconds = (state1.cycle - state0.cycle) / F_CPU_HZ
        frame_rate = (state1.tx_frames - state0.tx_frames) / seconds
        busy = (state1.pass_cycles - state0.pass_cycles) - \
            (state1.passes - state0.passes) * state1.pass_min
        busy_per_period = busy / periods
        irq_off_per_period = (state1.irq_off_cycles - state0.irq_off_cycles) / periods
        bytes_per_s = (state1.tx_bytes - state0.tx_bytes) / seconds
        print(f"\n{board.name} ({board.mcu}, {n} leg(s)) under simavr, {periods} periods with a "
              f"command each: {busy_per_period:.0f} of 16000 cycles per 1 ms period busy "
              f"({100 * busy_per_period / 16000:.1f} %; idle loop() pass {state1.pass_min} "
              f"cycles), of which {irq_off_per_period:.0f} with interrupts off; "
              f"{frame_rate:.1f} frames/s, {bytes_per_s:.0f} B/s up, "
              f"{(state1.rx_bytes - state0.rx_bytes) / seconds:.0f} B/s down; UART0 UBRR0="
              f"{state1.ubrr} U2X0={state1.u2x}: {state1.baud:.0f} baud; mean byte-to-byte time in "
              f"a frame {state1.tx_gap_cycles / state1.tx_gaps:.0f} cycles "
              f"({state1.wire_baud:.0f} baud achieved); {overruns} of {len(streamed)} frames "
              f"flagged OVERRUN; sample stamps within {jitter_us} us of the 1 ms grid")
        assert state1.baud == 1_000_000
        assert 0 < frame_rate <= 1000.0 + 1000.0 / periods
        assert abs(frame_rate - len(streamed) / seconds) <= 2000.0 / periods
        assert 0 < busy_per_period <= 16000
        # 4. Commands stop: the DAC must go to the configured safe value within the bound.
        last_value = rig.arduino.dac[0]
        applied_at = next(w.cycle for w in rig.arduino.dac_writes
                          if w.channel == 0 and w.counts == last_value)
        rig.step(70)
        safe_value = config.legs[0][0]
        safe_at = next(w.cycle for w in rig.arduino.dac_writes
                       if w.channel == 0 and w.cycle > applied_at and w.counts == safe_value)
        elapsed_ms = (safe_at - applied_at) / F_CPU_HZ * 1e3
        print(f"{board.name}: watchdog {config.watchdog_ms} ms: valve DAC (SPI) at the safe value "
              f"{elapsed_ms:.3f} ms after the last command's DAC write")
        # The bound of docs/PROTOCOL.md: more than watchdog_ms, at most one sample later (plus
        # that sample's conversion and framing: the firmware runs the watchdog in loop()).
        # A skipped sample (OVERRUN) can add one more period.
        assert config.watchdog_ms < elapsed_ms <= config.watchdog_ms + 2 * config.period_us / 1000
        assert all(rig.arduino.dac[leg] == config.legs[leg][0] for leg in range(n))
        assert rig.frames()[-1].watchdog_mask == (1 << n) - 1
    finally:
        rig.close()


def test_the_real_binary_keeps_1_khz_with_commands_streaming(built, harness_built):
    """Every sample sent (no OVERRUN, 1000 frames/s) while a command arrives every period."""
    from hipwalk_driver.core import codec
    from hipwalk_driver.core.simavr import F_CPU_HZ

    board, _, _ = built
    n = board.legs
    rig = FirmwareOnSimavr(board, [512] * 16)
    try:
        rig.step(3)
        rig.send(codec.encode(codec.ConfigFrame(1, 50, 1000, tuple((2048, 0, 4095) for _ in range(n)))))
        rig.step(3)
        start, state0 = len(rig.pieces), rig.arduino.harness.state
        periods = 100
        for k in range(periods):
            rig.send(codec.encode(codec.CommandFrame(rig.frames()[-1].seq, (k + 1) & 0xFF, (1 << n) - 1,
                                                     (1 << n) - 1, tuple(1500 + k for _ in range(n)))))
            rig.step()
        state1 = rig.arduino.harness.state
        frames = rig.frames(start)
        rate = (state1.tx_frames - state0.tx_frames) / ((state1.cycle - state0.cycle) / F_CPU_HZ)
        assert not [f.seq for f in frames if f.status & codec.STATUS_OVERRUN]
        assert abs(rate - 1000.0) <= 1000.0 / periods
    finally:
        rig.close()
