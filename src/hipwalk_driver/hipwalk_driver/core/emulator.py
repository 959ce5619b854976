"""Arduino emulator: the firmware's behaviour on a pseudo-terminal, backed by the plant.

ROS-free. It opens a pty (:class:`~hipwalk_driver.core.pty_port.PtyPort`),
speaks protocol version 1 (docs/PROTOCOL.md) on it exactly as the firmware
does, and stands in for the rig with
:class:`~hipwalk_driver.core.arduino_rig.ArduinoRig`: the sensors are those of
:class:`hipwalk_sim.core.simulated_leg.SimulatedLeg` (truth plant and sensor
noise of sim.yaml), turned into ADC counts with the inverse of driver.yaml's
calibration, and the valve set-point it receives (DAC counts) is turned back
into a valve current that drives the plant. So the real driver, through real
serial I/O, runs the full graph (the program:
:mod:`hipwalk_driver.tools.arduino_emulator`)::

    arduino_emulator --link /tmp/hipwalk_arduino &
    bringup --hardware --port /tmp/hipwalk_arduino

Like the Arduino it runs on the wall clock: one sample per period at
absolute deadlines (:class:`~hipwalk_driver.core.emulator_clock.Pacer`: a
late tick is caught up, never skipped unless the process was stopped for
over a second). Per tick: read what the host sent and apply it through
:class:`~hipwalk_driver.core.supervisor.ValveSupervisor` (the firmware's
failsafe, same rules), run the watchdog, sample the plant and send the
frame, then advance the plant one period with the valve set-points held. Its
clock (``t_us`` of the frames) is that of the plant: ``start_us + k *
period_us``, wrapping at 2^32 like ``micros()``
(:class:`~hipwalk_driver.core.emulator_clock.EmulatorClock`).

With ``--host-lockstep S`` it runs in **host lockstep** instead (as
``arduino_simavr --host-lockstep S``; see :meth:`ArduinoEmulator.run` and
:mod:`hipwalk_driver.core.host_lockstep`): once the host speaks, each period
that sent a sensor frame holds the emulator's clock until the host's command
answering that frame is on the pty (at most S seconds of wall clock, then
counted as a miss), never running ahead of the wall clock; a host silent for
:data:`~hipwalk_driver.core.host_lockstep.HOST_GONE_S` of holding has gone (no
holding until it speaks again), so the watchdog, a stall or an unplug play
out on the emulator's own clock. That clock is the plant's: every bound
(watchdog + one period) is then measured on it, whatever the host's load.

Faults (:mod:`hipwalk_driver.core.faults`: ``corrupt P``, ``drop P``, ``stall S``,
``unplug S [reset]``, ``clear``), rig faults (what ``rig_check`` must catch;
:mod:`hipwalk_driver.core.rig_faults`: ``sensor``, ``slow``, ``jitter``,
``watchdog``, ``reversed``, ``estop``) and rig actions (what a person does to the
rig by hand, for ``calibrate``; :mod:`hipwalk_driver.core.rig`) are switched
at run time by datagrams on ``--control``. An unplug closes the pty (the host
sees a hang-up) and removes its link; a new pty appears under the same link
after S seconds. The S of ``stall`` and ``unplug`` is wall-clock time on the
wall clock, and **emulator-clock time in host lockstep** (S x rate_hz
periods, never less than S seconds of wall clock). Every safe-state
transition of a leg is a :class:`~hipwalk_driver.core.valve_events.ValveEvent`
(``--events`` writes them as JSON lines).
"""
from __future__ import annotations

import select
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from hipwalk_control.core.params import Config
from hipwalk_driver.core import codec, faults, host_lockstep, rig, rig_faults
from hipwalk_driver.core.arduino_rig import ArduinoRig
from hipwalk_driver.core.calibration import DriverConfig
from hipwalk_driver.core.emulator_clock import EmulatorClock, Pacer
from hipwalk_driver.core.pty_port import PtyPort
from hipwalk_driver.core.supervisor import ValveSupervisor
from hipwalk_driver.core.valve_events import ValveEvent, ValveEventLog

_U32 = 0xFFFFFFFF
#: DAC mid-scale: the firmware's safe output before configuration (the V/I stage centres the spool there).
DEFAULT_SAFE_FRACTION = 0.5
#: The emulator's build identity in its identity frame (no firmware build: no hash).
EMULATOR_BUILD_ID = 0


@dataclass
class EmulatorCounters:
    """What the emulator did (for tests and the exit summary; the plant's are
    :attr:`ArduinoEmulator.rig`'s counters)."""

    ticks: int = 0
    frames_sent: int = 0
    frames_dropped: int = 0       # dropped by the 'drop' fault
    frames_corrupted: int = 0     # damaged by the 'corrupt' fault
    frames_stalled: int = 0       # not sent during a 'stall' or while unplugged
    tx_overflow: int = 0          # not (fully) sent because the host did not read
    commands: int = 0             # command frames applied
    configs: int = 0              # configurations accepted
    rx_errors: int = 0            # frames refused (as reported in SensorFrame.rx_errors)
    resyncs: int = 0              # the process was stopped and the clock jumped
    errors: int = 0               # unexpected exceptions in a tick (reported, not fatal)
    host_waits: int = 0           # periods held until the host's answer arrived (host lockstep)
    host_missed: int = 0          # periods whose answer did not come within host_lockstep_s
    host_gone: int = 0            # times the host was taken as gone (HOST_GONE_S of misses)
    rx_bytes: int = 0             # bytes received from the host


class ArduinoEmulator:
    """The firmware on a pty, with the plant behind it.

    Parameters
    ----------
    config : Config
        Plant, sensor and control parameters (the YAML files of hipwalk_bringup).
    driver : DriverConfig
        Calibration (its inverse turns SI values into counts) and ADC/DAC bits.
    n_legs : int
        Legs of this Arduino (1 or 2; leg slot i uses calibration slot i).
    link : path, optional
        A symlink to the pty's slave that follows it across ``unplug``.
    start_us : int
        The clock's value at the first sample (set near 2^32 to test the wrap).
    seed : int, optional
        Faults' random seed; the sensor noise uses sim.seed + leg as the sim node does.
    on_event : callable, optional
        Called with every :class:`~hipwalk_driver.core.valve_events.ValveEvent`
        (from the emulator's thread).
    on_record : callable, optional
        Called with a dict for every other notable event (fault switched,
        unplugged, plugged), for logs.
    host_lockstep_s : float
        > 0: host lockstep (see :meth:`run`), each period held at most this
        long (s of wall clock) for the host's answer; 0: the wall clock.
    """

    def __init__(self, config: Config, driver: DriverConfig, n_legs: int = 1,
                 link: str | Path | None = None, start_us: int = 0, seed: int = 0,
                 on_event: Callable[[ValveEvent], None] | None = None,
                 on_record: Callable[[dict], None] | None = None,
                 host_lockstep_s: float = 0.0) -> None:
        self.rig = ArduinoRig(config, driver, n_legs, on_failure=self._plant_failure)
        if not host_lockstep_s >= 0.0:
            raise ValueError(f"host_lockstep_s must be >= 0, got {host_lockstep_s!r}")
        self.config = config
        self.driver = driver
        self.host_lockstep_s = float(host_lockstep_s)
        self.n_legs = n_legs
        self.pty = PtyPort(link)
        self.link = self.pty.link
        self.period_us = round(config.control.period_s * 1e6)
        self.clock = EmulatorClock(self.period_us, start_us)
        self._on_record = on_record
        self._default_safe = round(((1 << driver.dac_bits) - 1) * DEFAULT_SAFE_FRACTION + 0.5)
        self.counters = EmulatorCounters()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.faults = faults.FaultInjector(seed, self.fault_clock_us, self._lock)
        self.rig_faults = rig_faults.RigFaults(n_legs, driver.adc_bits, driver.dac_bits,
                                               self.period_us, seed)
        # Host lockstep: frames read while holding (applied at the next tick), whether the
        # host spoke on this pty, its silence, and the sequence of this tick's intact
        # sensor frame (None: none sent, nothing to answer).
        self._pending: list[codec.Frame] = []
        self._host_spoke = False
        self._silence = host_lockstep.HostSilence()
        self._awaiting: int | None = None
        #: What the identity frame says (tests replace it to play another firmware).
        self.identity = codec.IdentityFrame(codec.PROTOCOL_VERSION, codec.BOARD_OTHER, n_legs,
                                            EMULATOR_BUILD_ID)
        self.valves = ValveEventLog(n_legs, 0, on_event)
        self.events = self.valves.events
        self._reset_arduino()
        self.valves.prev_safe_mask = self.supervisor.safe_mask

    # --- Arduino state ----------------------------------------------------------
    def _reset_arduino(self) -> None:
        """The firmware's state after a reset (the valve events keep their last safe mask)."""
        self.supervisor = ValveSupervisor(self.n_legs, self._default_safe)
        self._decoder = codec.FrameDecoder(skip_partial=False)
        self._decoder_errors = 0
        self._decoder_length_errors = 0
        self._seq = 0
        self.clock.restart()
        self._rx_overflow = False
        self._overrun = False
        self._rx_errors = 0
        self.valves.forget_commands()
        self._identity_due = True  # the firmware's setup() sends it at boot

    def fault_clock_us(self) -> int:
        """Microseconds on the clock the timed faults (stall, unplug) count on
        (:meth:`~hipwalk_driver.core.emulator_clock.EmulatorClock.fault_us`)."""
        return self.clock.fault_us(self.host_lockstep_s > 0.0)

    # --- pty ----------------------------------------------------------------------
    def open_port(self) -> str:
        """Create the pty (and its link); returns the slave's device path."""
        self._host_spoke = False  # a new port: no host has spoken on it yet
        self._pending = []
        return self.pty.open()

    def close_port(self) -> None:
        """Close the pty (the host's open port hangs up) and remove the link."""
        self.pty.close()

    @property
    def port(self) -> str:
        """Where the host opens the port: the link if there is one, else the slave device."""
        return self.pty.port

    # --- control ------------------------------------------------------------------
    def control(self, line: str) -> str:
        """Apply one control command (``corrupt 0.05``, ``stall 0.5``, ``clear``, ...)."""
        words = line.split()
        if not words:
            return "empty"
        name, args = words[0], words[1:]
        try:
            if self.faults.control(name, args):
                if name == "clear":
                    with self._lock:
                        self.rig_faults.clear()
            elif name in rig_faults.COMMANDS:
                with self._lock:  # (between two periods)
                    self.rig_faults.control(name, args)
            elif name == "quit" and not args:
                self.request_stop()
            elif name in rig.COMMANDS:
                self.rig.holds.control(name, args)
            else:
                return f"unknown command {line!r}"
        except ValueError as exc:
            return f"bad command {line!r}: {exc}"
        self._emit_raw({"event": "fault", "command": line.strip(), "t_us": self.clock.t_us,
                        "wall_ns": time.monotonic_ns()})
        return "ok"

    # --- running ------------------------------------------------------------------
    def start(self) -> str:
        """Open the port and run in a thread; returns the port path."""
        if not self.pty.is_open:
            self.open_port()
        self._stop.clear()
        self._thread = threading.Thread(target=self.run, name="arduino_emulator", daemon=True)
        self._thread.start()
        return self.port

    def request_stop(self) -> None:
        """Make :meth:`run` return after the current tick (safe from a signal handler)."""
        self._stop.set()

    def stop(self) -> None:
        """Stop the thread and close the port."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.close_port()

    def run(self, poll: Callable[[], None] | None = None) -> None:
        """The loop (until :meth:`stop` or ``quit``); ``poll`` is called every tick.

        On the wall clock: one tick per period at absolute deadlines (late
        ticks caught up). In host lockstep (``host_lockstep_s`` > 0): once
        the host has spoken on this pty, a tick that sent an intact sensor
        frame is followed by :meth:`wait_for_host` (its answer, at most
        ``host_lockstep_s``); a tick more than one period late (held) is not
        caught up, the deadlines start again from then: the emulator's clock
        never runs ahead of the wall clock, and a loaded host slows it
        instead of leaving periods unanswered. A host whose
        holds went unanswered for
        :data:`~hipwalk_driver.core.host_lockstep.HOST_GONE_S` in all has
        gone: no holding until it sends a byte again.
        """
        if not self.pty.is_open:
            self.open_port()
        pacer = Pacer(self.period_us * 1e-6)
        lockstep = self.host_lockstep_s > 0.0
        while not self._stop.is_set():
            skipped = pacer.wait(lockstep)
            if skipped is not None:
                self.clock.skip(skipped)
                self._overrun = True
                self.counters.resyncs += 1
            try:
                if poll is not None:
                    poll()
                self.tick()
                if lockstep:
                    self._hold_for_host()
            except Exception as exc:  # the Arduino never stops: report and go on
                self.counters.errors += 1
                if self.counters.errors == 1:
                    print(f"arduino_emulator: error in a tick: {exc!r} (counted, not repeated)",
                          file=sys.stderr, flush=True)
                self._emit_raw({"event": "error", "error": repr(exc), "t_us": self.clock.t_us,
                                "wall_ns": time.monotonic_ns()})

    def tick(self) -> None:
        """One sample period (called by :meth:`run`; tests may call it directly)."""
        with self._lock:
            self._tick()

    # --- host lockstep ------------------------------------------------------------
    def _hold_for_host(self) -> None:
        """After a tick in host lockstep: wait for the answer to its frame (see :meth:`run`)."""
        if self._awaiting is None or not self._host_spoke:
            return
        if self._silence.gone:
            return  # gone: the emulator's own clock until the host speaks again
        if self.wait_for_host(self._awaiting, self.host_lockstep_s):
            self.counters.host_waits += 1
            return
        self.counters.host_missed += 1
        gone = self._silence.missed(self.host_lockstep_s)
        self._emit_raw({"event": "host_missed", "seq": self._awaiting, "t_us": self.clock.t_us,
                        "wall_ns": time.monotonic_ns()})
        if gone:
            self.counters.host_gone += 1
            self._emit_raw({"event": "host_gone", "t_us": self.clock.t_us,
                            "wall_ns": time.monotonic_ns()})

    def wait_for_host(self, seq: int, timeout_s: float) -> bool:
        """Hold until the host's command answering sensor frame ``seq`` is on the pty.

        Answered: see :func:`~hipwalk_driver.core.host_lockstep.answered`.
        What is read is kept and applied at the next tick, as if it had
        arrived during the period. False after ``timeout_s`` (s of wall
        clock), or when the port is closed or the emulator stops.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                if not self.pty.is_open:
                    return False
                data = self._receive()
                if data:
                    self._pending += self._decoder.feed(data)
                    if host_lockstep.answered(self._pending, seq, self.n_legs):
                        return True
                master = self.pty.master
            remaining = deadline - time.monotonic()
            if remaining <= 0.0 or self._stop.is_set():
                return False
            try:
                ready, _, _ = select.select([master], [], [], min(remaining, 0.01))
            except (OSError, ValueError):  # closed meanwhile
                return False
            if ready and not data:
                time.sleep(0.0002)  # readable but nothing came (hang-up): do not spin

    # --- the firmware's loop() ----------------------------------------------------
    def _tick(self) -> None:
        now = self.fault_clock_us()
        self._handle_unplug(now)
        wall_ns = time.monotonic_ns()
        t_wire = self.clock.clock_us
        # 1. What the host sent since the last tick (with what came while holding for it).
        frames, self._pending = self._pending, []
        for frame in frames + self._decoder.feed(self._receive()):
            self._apply(frame, t_wire, wall_ns)
        errors = sum(self._decoder.errors.values())
        if errors != self._decoder_errors:
            self._rx_errors += errors - self._decoder_errors
            self._decoder_errors = errors
        if self._decoder.errors["length"] != self._decoder_length_errors:
            self._rx_overflow = True  # (the firmware reports only over-long pieces this way)
            self._decoder_length_errors = self._decoder.errors["length"]
        # 2. The watchdog.
        self.rig_faults.watchdog_tick(self.supervisor, t_wire)
        self._record_transitions(wall_ns, "watchdog")
        self._send_identity_if_due(now)
        # 3. Sample, send.
        frame = codec.SensorFrame(
            seq=self._seq & _U32, t_us=self.rig_faults.stamp(t_wire),
            status=((codec.STATUS_CONFIGURED if self.supervisor.configured else 0)
                    | (codec.STATUS_OVERRUN if self._overrun else 0)
                    | (codec.STATUS_RX_OVERFLOW if self._rx_overflow else 0)),
            safe_mask=self.supervisor.safe_mask, watchdog_mask=self.supervisor.watchdog_mask,
            rx_errors=self._rx_errors & 0xFFFF, cmd_seq=self.supervisor.cmd_seq & _U32,
            legs=tuple(self.rig_faults.counts(i, self.rig.sample_counts(i))
                       for i in range(self.n_legs)))
        if self.rig_faults.frame_skipped(self.counters.ticks):
            self._awaiting = None
        else:
            self._overrun = self._rx_overflow = False
            self._seq += 1
            self._awaiting = frame.seq if self._send(codec.encode(frame), now) else None
        # 4. The plant over the next period, valve set-points held.
        for i in range(self.n_legs):
            self.rig.advance_plant(i, self.rig_faults.valve_output(self.supervisor, i)
                                   if self.supervisor.configured
                                   else None)  # DAC mid-scale before configuration: spool centred
        self.clock.advance()
        self.counters.ticks += 1
        self.counters.rx_errors = self._rx_errors

    def _plant_failure(self, leg: int, exc: ValueError) -> None:
        """The rig put a leg whose plant failed back at rest: log it."""
        self._emit_raw({"event": "plant_failure", "leg": leg, "error": str(exc),
                        "t_us": self.clock.t_us, "wall_ns": time.monotonic_ns()})

    def _identity_frame_handled(self, frame: codec.Frame) -> bool:
        """True if ``frame`` is about the identity: a request is answered at this tick (as
        the firmware answers it from ``loop()``), an identity frame from the host refused."""
        if isinstance(frame, codec.IdentifyFrame):
            self._identity_due = True
            return True
        if isinstance(frame, codec.IdentityFrame):
            self._rx_errors += 1  # the host never sends one
            return True
        return False

    def _send_identity_if_due(self, now_us: int) -> None:
        """Send :attr:`identity` after the boot or a request (faults apply, as to any frame)."""
        if self._identity_due:
            self._identity_due = False
            self._send(codec.encode(self.identity), now_us)

    def _apply(self, frame: codec.Frame, t_wire: int, wall_ns: int) -> None:
        if self._identity_frame_handled(frame):
            return
        if isinstance(frame, codec.ConfigFrame):
            if frame.period_us != self.period_us:
                self._rx_errors += 1  # the emulated plant runs at control.rate_hz only
                return
            if self.supervisor.on_config(frame):
                self.counters.configs += 1
                self._record_transitions(wall_ns, "configured")
            else:
                self._rx_errors += 1
        elif isinstance(frame, codec.CommandFrame):
            if self.supervisor.on_command(frame, t_wire):
                self.rig_faults.unlatched_estop(self.supervisor, frame, t_wire)
                self.counters.commands += 1
                for i in range(self.n_legs):
                    bit = 1 << i
                    if frame.enable_mask & bit and frame.fresh_mask & bit:
                        self.valves.commanded(i, self.clock.t_us, wall_ns)
                self._record_transitions(wall_ns, "disabled")
        else:
            self._rx_errors += 1  # a sensor frame sent to the Arduino

    def _record_transitions(self, wall_ns: int, safe_reason: str) -> None:
        self.valves.record(self.supervisor.safe_mask, self.clock.t_us, wall_ns, safe_reason)

    def _emit_raw(self, record: dict) -> None:
        if self._on_record is not None:
            self._on_record(record)

    # --- I/O ----------------------------------------------------------------------
    def _receive(self) -> bytes:
        data = self.pty.read()
        if data:
            self._host_spoke = True
            self._silence.spoke()
            self.counters.rx_bytes += len(data)
        return data

    def _send(self, wire: bytes, now_us: int) -> bool:
        """Send a frame (faults applied); True if it went out whole and intact."""
        if not self.pty.is_open or self.faults.stalled(now_us):
            self.counters.frames_stalled += 1
            return False
        verdict, wire = self.faults.mangle(wire)
        if verdict == "dropped":
            self.counters.frames_dropped += 1
            return False
        if verdict == "corrupted":
            self.counters.frames_corrupted += 1  # the host cannot answer what it cannot decode
        if self.pty.write(wire) == len(wire):
            self.counters.frames_sent += 1
            return verdict == "intact"
        self.counters.tx_overflow += 1
        return False

    def _handle_unplug(self, now_us: int) -> None:
        if self.faults.unplugged(now_us):
            if self.pty.is_open:
                self.close_port()
                self._emit_raw({"event": "unplugged", "t_us": self.clock.t_us,
                                "wall_ns": time.monotonic_ns()})
            return
        if self.pty.is_open:
            return
        reset = self.faults.replug()
        if reset is None:
            return
        if reset:
            self._reset_arduino()
            self._record_transitions(time.monotonic_ns(), "reset")
        self.open_port()
        self._emit_raw({"event": "plugged", "port": self.pty.slave_name, "t_us": self.clock.t_us,
                        "wall_ns": time.monotonic_ns()})
