"""The real firmware binary in the loop: simavr runs it, the plant stands behind it.

ROS-free. ``firmware/simavr/hipwalk_simavr`` (C, libsimavr + libsimavrparts)
loads the compiled sketch (``build/firmware/<board>/hipwalk_arduino.elf``)
on a simulated ATmega328P (Uno, one leg) or ATmega2560 (Mega, two legs) at
16 MHz and bridges its UART0 to a pseudo-terminal (simavr's ``uart_pty``):
the host's driver talks to that pty exactly as to the board. This module
drives the harness over its stdin/stdout in **lockstep**: per control
period it sets the ADC inputs from the plant, lets the AVR run that
period's 16 000 cycles, reads back the MCP4922 words the firmware wrote over
SPI (the valve output, seen on the simulated bus, not in the firmware's
report) and advances the plant one period with the newest DAC value held.
The plant is the one the emulator stands on
(:class:`~hipwalk_driver.core.arduino_rig.ArduinoRig`: hipwalk_sim's
SimulatedLeg, the inverse calibration, the cylinder's end caps), not a copy.

The simulated clock runs no faster than the wall clock (``realtime=True``):
the host then sees the board's timing when simavr keeps up, and a slower
board (every period still complete and in order) when it does not.

    arduino_simavr --board uno --link /tmp/hipwalk_avr &
    bringup --hardware --port /tmp/hipwalk_avr
"""
from __future__ import annotations

import os
import struct
import subprocess
import time
import tty
from dataclasses import dataclass
from pathlib import Path

from hipwalk_driver.core import codec
from hipwalk_driver.core.host_lockstep import HostSilence
from hipwalk_driver.core.pty_port import publish_link, read_available, remove_link

F_CPU_HZ = 16_000_000
CMD_RUN = 1
CMD_QUIT = 2
_REQUEST = struct.Struct("<II16H")
_REPLY = struct.Struct("<QIIQQIIQQQQHBBQQI")
_EVENT = struct.Struct("<QH")
#: simavr's cpu states (sim_avr.h) that end a run.
CPU_DONE, CPU_CRASHED = 6, 7

#: Board -> (simavr MCU, legs the sketch is built for, DAC chip-select pin D10 as port/bit).
BOARDS = {"uno": ("atmega328p", 1, ("B", 2)),
          "mega": ("atmega2560", 2, ("B", 4))}

WORKSPACE = Path(__file__).resolve().parents[4]


def default_build() -> Path:
    """Where ``make -C firmware BUILD=... avr harness`` puts its outputs in this workspace."""
    return WORKSPACE / "build" / "firmware"


@dataclass(frozen=True)
class DacWrite:
    """One 16-bit MCP4922 word clocked out over SPI (chip select released)."""

    cycle: int
    channel: int
    counts: int


@dataclass
class HarnessState:
    """The harness's cumulative figures after a run (see hipwalk_simavr.c)."""

    cycle: int = 0
    cpu_state: int = 0
    passes: int = 0
    pass_cycles: int = 0
    pass_min: int = 0
    pass_max: int = 0
    irq_off_cycles: int = 0
    tx_bytes: int = 0
    tx_frames: int = 0
    rx_bytes: int = 0
    ubrr: int = 0
    u2x: int = 0
    spi_fixes: int = 0
    tx_gap_cycles: int = 0
    tx_gaps: int = 0
    rx_pending: int = 0

    @property
    def wire_baud(self) -> float:
        """Baud achieved within frames: 10 bits (8N1) per mean byte-to-byte time."""
        return 10 * F_CPU_HZ * self.tx_gaps / self.tx_gap_cycles if self.tx_gap_cycles else 0.0

    @property
    def baud(self) -> float:
        """UART0's baud rate from the registers the firmware set (UBRR0, U2X0)."""
        return F_CPU_HZ / ((8 if self.u2x else 16) * (self.ubrr + 1))

    @property
    def busy_cycles(self) -> int:
        """Cycles of all loop() passes beyond the idle poll (ISRs, framing, commands)."""
        return self.pass_cycles - self.passes * self.pass_min


class SimavrHarness:
    """The C harness process: start it, run it for some cycles, read the DAC back."""

    def __init__(self, harness: str | Path, elf: str | Path, mcu: str, cs: tuple[str, int]) -> None:
        for path in (harness, elf):
            if not Path(path).exists():
                raise FileNotFoundError(f"{path} is missing: make -C firmware BUILD={default_build()} "
                                        f"avr harness")
        self._process = subprocess.Popen([str(harness), mcu, str(elf), cs[0], str(cs[1])],
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=subprocess.DEVNULL,
                                         # Not in our process group: a Ctrl-C or SIGTERM to the
                                         # group stops us, and we stop it (QUIT, or EOF on its stdin).
                                         start_new_session=True)
        line = self._process.stdout.readline().decode(errors="replace").split()
        if len(line) != 2 or line[0] != "PTY":
            self.close()
            raise RuntimeError(f"hipwalk_simavr did not start (said {line!r})")
        self.pty = line[1]
        self.state = HarnessState()

    def run(self, cycles: int, adc_counts: list[int]) -> list[DacWrite]:
        """Set the ADC inputs (10-bit counts per channel), run ``cycles``; the DAC words written."""
        counts = (list(adc_counts) + [0] * 16)[:16]
        self._process.stdin.write(_REQUEST.pack(CMD_RUN, cycles, *counts))
        self._process.stdin.flush()
        raw = self._read(_REPLY.size)
        fields = _REPLY.unpack(raw)
        n_events = fields[2]
        self.state = HarnessState(fields[0], fields[1], *fields[3:])
        writes = []
        for _ in range(n_events):
            cycle, word = _EVENT.unpack(self._read(_EVENT.size))
            writes.append(DacWrite(cycle, word >> 15, word & 0x0FFF))
        if self.state.cpu_state in (CPU_DONE, CPU_CRASHED):
            raise RuntimeError(f"the simulated AVR stopped (state {self.state.cpu_state})")
        return writes

    def _read(self, size: int) -> bytes:
        data = self._process.stdout.read(size)
        if data is None or len(data) != size:
            raise RuntimeError("hipwalk_simavr exited")
        return data

    def close(self) -> None:
        if self._process.poll() is None:
            try:
                self._process.stdin.write(_REQUEST.pack(CMD_QUIT, 0, *[0] * 16))
                self._process.stdin.flush()
                self._process.wait(timeout=5)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self._process.kill()
                self._process.wait()
        for stream in (self._process.stdin, self._process.stdout):
            try:
                stream.close()
            except OSError:
                pass


@dataclass
class SimavrCounters:
    periods: int = 0
    dac_writes: int = 0
    dropped_bytes: int = 0    # sent before the host's first byte (nobody listening)
    host_waits: int = 0       # periods held until the host's command was on the pty (host lockstep)
    host_missed: int = 0      # periods whose answer did not come within host_lockstep_s
    behind_s: float = 0.0     # how far the simulated clock fell behind the wall clock (max)
    wall_s: float = 0.0


class SimavrArduino:
    """The firmware binary under simavr with the rig's plant behind it, in lockstep.

    Parameters
    ----------
    config, driver
        As for :class:`~hipwalk_driver.core.arduino_rig.ArduinoRig` (the plant's and the
        calibration's YAML).
    board : {"uno", "mega"}
        Which build to run (Uno: 1 leg, Mega 2560: 2 legs).
    build : path, optional
        The folder of ``make -C firmware avr harness`` (default build/firmware).
    link : path, optional
        A symlink to the pty (where the host opens the port).
    adc_source : callable, optional
        ``adc_source(period) -> list of 16 counts`` instead of the plant's sensors (tests).
    """

    def __init__(self, config, driver, board: str = "uno", build: str | Path | None = None,
                 link: str | Path | None = None, adc_source=None) -> None:
        # Not at import: flash takes BOARDS from here and needs no plant (nor numba).
        from hipwalk_driver.core.arduino_rig import ArduinoRig

        mcu, n_legs, cs = BOARDS[board]
        build = Path(build) if build is not None else default_build()
        self.board, self.mcu, self.n_legs = board, mcu, n_legs
        self.period_us = round(config.control.period_s * 1e6)
        self.cycles_per_period = F_CPU_HZ * self.period_us // 1_000_000
        # The plant, its sensors and its valve, as the Arduino sees them.
        self.rig = ArduinoRig(config, driver, n_legs)
        self._adc_source = adc_source
        self._adc: list[int] = []
        self.harness = SimavrHarness(build / "hipwalk_simavr", build / board / "hipwalk_arduino.elf",
                                     mcu, cs)
        self.dac = [None] * 4             # newest word per DAC channel (counts)
        self.dac_writes: list[DacWrite] = []
        self.keep_writes = True
        self.counters = SimavrCounters()
        self.link = Path(link) if link is not None else None
        if self.link is not None:
            publish_link(self.link, self.harness.pty)

    @property
    def port(self) -> str:
        return str(self.link) if self.link is not None else self.harness.pty

    @property
    def t_s(self) -> float:
        """Simulated time since the AVR's reset (s)."""
        return self.harness.state.cycle / F_CPU_HZ

    def adc_inputs(self) -> list[int]:
        if self._adc_source is not None:
            return list(self._adc_source(self.counters.periods))
        counts = []
        for leg in range(self.n_legs):
            counts.extend(self.rig.sample_counts(leg))
        return counts

    def step(self, cycles: int | None = None) -> list[DacWrite]:
        """One control period (or ``cycles``) of the AVR, then the plant over it."""
        self._adc = self.adc_inputs()
        writes = self.harness.run(cycles or self.cycles_per_period, self._adc)
        for write in writes:
            self.dac[write.channel] = write.counts
        if self.keep_writes:
            self.dac_writes.extend(writes)
        self.counters.dac_writes += len(writes)
        if self._adc_source is None:
            for leg in range(self.n_legs):
                self.rig.advance_plant(leg, self.dac[leg])
        self.counters.periods += 1
        return writes

    def pending_host_bytes(self) -> int:
        """Bytes the host wrote that simavr's pty thread holds and the AVR has not received."""
        self.harness.run(0, self._adc)  # no cycle: only the state (the ADC inputs unchanged)
        return self.harness.state.rx_pending

    def wait_for_host(self, n_bytes: int, timeout_s: float) -> bool:
        """Hold the simulated clock until ``n_bytes`` from the host are pending (see above)."""
        deadline = time.monotonic() + timeout_s
        while True:
            if self.pending_host_bytes() >= n_bytes:
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.0002)

    def run(self, seconds: float | None = None, realtime: bool = True, stop=None,
            host_lockstep_s: float = 0.0) -> None:
        """Step until ``seconds`` of simulated time, or ``stop()`` is true; paced to the wall clock.

        Until the host's first byte reaches the AVR, what the firmware sends is
        read and dropped here, as a serial line with nobody listening drops it
        (otherwise the pty would hand a host that opens it late a backlog of
        old frames, and then, the buffer having been full, a jump in time).

        ``host_lockstep_s`` > 0: once the host speaks, every period that sent
        a sensor frame waits (at most this long on the wall clock) for the
        host's answer, a command frame, before the simulated clock goes on,
        so the loop closes within one simulated period whatever the host's
        load, and a host whose controllers are still starting costs only
        simulated milliseconds. A host silent for
        :data:`~hipwalk_driver.core.host_lockstep.HOST_GONE_S` of waiting has
        gone: no more waiting until it speaks again.
        """
        command_bytes = codec.wire_size(codec.COMMAND_TYPE, self.n_legs)
        silence = HostSilence()
        start = time.monotonic()
        end_cycle = None if seconds is None else self.harness.state.cycle + int(seconds * F_CPU_HZ)
        listener = os.open(self.harness.pty, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(listener)
        try:
            while (end_cycle is None or self.harness.state.cycle < end_cycle) and not (stop and stop()):
                frames, received = self.harness.state.tx_frames, self.harness.state.rx_bytes
                self.step()
                state = self.harness.state
                if state.rx_bytes > received:
                    silence.spoke()
                if (host_lockstep_s > 0 and listener is None and not silence.gone
                        and state.tx_frames > frames):
                    if self.wait_for_host(command_bytes, host_lockstep_s):
                        self.counters.host_waits += 1
                    else:
                        silence.missed(host_lockstep_s)
                        self.counters.host_missed += 1
                if listener is not None:
                    if self.harness.state.rx_bytes:
                        os.close(listener)
                        listener = None
                    else:
                        self.counters.dropped_bytes += len(read_available(listener))
                ahead = self.t_s - (time.monotonic() - start)
                if realtime and ahead > 0:
                    time.sleep(ahead)
                self.counters.behind_s = max(self.counters.behind_s, -ahead)
        finally:
            if listener is not None:
                os.close(listener)
        self.counters.wall_s = time.monotonic() - start

    def close(self) -> None:
        self.harness.close()
        remove_link(self.link)
