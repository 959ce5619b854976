"""The serial link to the Arduino: port, stream, failsafe commands, health (no ROS).

:class:`SerialLink` owns the port (pyserial) and a reader thread with
explicit states (:class:`LinkState`)::

    DISCONNECTED --open ok--> IDENTIFYING --identity taken--> WAITING --valid frame--> STREAMING
         ^                       |                              |                      |   ^
         |                       +--identity refused, or none-->REFUSED                |   |
         |                          for identity_timeout_ms        +--no frame for stall_timeout--> STALLED
         +--read/write error (unplugged): log, retry with backoff (doubling)

* After every (re)open the link asks for the firmware's identity
  (:class:`~hipwalk_driver.core.codec.IdentifyFrame`, again every
  :data:`IDENTIFY_RETRY_S` until one arrives) and sends nothing else until
  an :class:`~hipwalk_driver.core.codec.IdentityFrame` is taken
  (:func:`hipwalk_driver.core.identity.refusal`). A refused identity, or
  none within ``driver.identity_timeout_ms``, leaves the link REFUSED:
  nothing else is ever sent, so the unconfigured firmware keeps every valve
  safe, and the diagnostics say why (ERROR). Sensor frames are not published
  until the identity is taken; a later one (the Arduino's boot) is checked again.

* Every valid sensor frame becomes a :class:`Sample` (SI values through the
  calibration, a ROS-time stamp, the published sequence) handed to
  ``on_sample`` in the reader thread, unless it is refused: a duplicate
  (the previous frame's ``seq`` and ``t_us`` again), a stale frame (``seq``
  going back while the Arduino says it is configured: not a restart), or a
  frame with an ADC count outside ``0 .. 2^adc_bits - 1`` (no sensor
  reading, so no sample; its header still counts). Each is counted, and
  logged at most once per
  :data:`~hipwalk_driver.core.log_throttle.LOG_THROTTLE_S`.
* After every (re)open, and whenever a frame says the Arduino is not
  configured (it was reset), the :class:`~hipwalk_driver.core.codec.ConfigFrame`
  (watchdog, period, safe set-points and limits per leg) is sent.
* :meth:`SerialLink.command` turns one leg's valve current into a command
  frame at once: a NaN or infinite current is never sent (that leg goes to
  its safe state), an out-of-range one is clamped to the command limits;
  :meth:`SerialLink.disable` sends every leg to its safe state now.
* Counters (CRC failures, framing errors, sequence gaps, late frames,
  stalls, reconnects, refused commands, ...) feed
  :func:`~hipwalk_driver.core.link_diagnosis.diagnose`, which gives
  OK/WARN/ERROR reports for ``/diagnostics``.

Beside it (hipwalk_driver/core/): the sequence numbers (stream_sequence.py), the
stamps (link_clock.py), the set-points (link_commands.py), the port's reads and
writes (serial_io.py), the health (link_status.py, link_diagnosis.py).
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace
from typing import Callable

import serial

from hipwalk_driver.core import codec, identity, serial_io
from hipwalk_driver.core.calibration import DriverConfig, adc_out_of_range, sanitize_current
from hipwalk_driver.core.link_clock import ArduinoClock
from hipwalk_driver.core.link_commands import LegCommands
from hipwalk_driver.core.link_status import LinkCounters, LinkSnapshot, LinkState
from hipwalk_driver.core.log_throttle import LogThrottle, more
from hipwalk_driver.core.stream_sequence import SequenceTracker

_U32 = 0xFFFFFFFF
#: A frame that says "not configured" triggers a ConfigFrame at most this often (s).
CONFIG_RETRY_S = 0.05
#: While no identity frame has arrived, the request is sent again this often (s).
IDENTIFY_RETRY_S = 0.2


@dataclass(frozen=True)
class Sample:
    """One sensor frame, converted."""

    sequence: int                    # published sequence (HipSensors.sequence)
    stamp_ns: int                    # ROS time of the sample
    legs: tuple[tuple[float, float, float, float], ...]  # per leg (p1 Pa, p2 Pa, piston m, knee rad)
    frame: codec.SensorFrame
    rx_ns: int                       # ROS time at which it was received


class SerialLink:
    """The link to one Arduino serving ``n_legs`` legs.

    Parameters
    ----------
    config : DriverConfig
        Port, baud, timeouts, limits, calibration (slot i for leg i).
    n_legs : int
        Legs the Arduino serves; a frame with another count is refused.
    period_us : int
        Sample period sent in the ConfigFrame (control.rate_hz).
    safe_current_a : sequence of float
        Per leg, the valve current of the safe state (spool centred).
    on_sample : callable
        Called with every :class:`Sample`, in the reader thread.
    now_ns : callable
        ROS time (ns); default the system clock.
    log : callable
        ``log(level, message)`` with level 'info', 'warn' or 'error'.
    serial_factory : callable
        Opens the port (``serial.Serial``-like); for tests.
    monotonic : callable
        The link's own clock (s) for its timeouts, backoff, retries and log
        throttling; default ``time.monotonic``; for tests.
    """

    def __init__(self, config: DriverConfig, n_legs: int, period_us: int,
                 safe_current_a: list[float], on_sample: Callable[[Sample], None],
                 now_ns: Callable[[], int] = time.time_ns,
                 log: Callable[[str, str], None] | None = None,
                 serial_factory: Callable[..., serial.Serial] | None = None,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        if not 1 <= n_legs <= len(config.calibration):
            raise ValueError(f"{n_legs} legs but driver.calibration has {len(config.calibration)} "
                             f"slot(s)")
        self.n_legs = n_legs
        self.period_us = period_us
        self._on_sample = on_sample
        self._now_ns = now_ns
        self._monotonic = monotonic
        self._log = log or (lambda level, message: None)
        self._serial_factory = serial_factory or serial_io.open_serial
        self._lock = threading.RLock()       # counters, state, command set-points
        self._write_lock = threading.Lock()  # one writer at a time
        self.counters = LinkCounters()
        self.state = LinkState.DISCONNECTED
        self.last_error = ""
        self.last_frame: codec.SensorFrame | None = None
        self._port: serial.Serial | None = None
        self._decoder = codec.FrameDecoder()
        self._clock = ArduinoClock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._write_failed: Exception | None = None
        self._config_generation = 0
        self._config_sent_generation = -1
        self._config_sent_at = -1.0
        self._sequence = SequenceTracker()
        self.last_refused = ""            # the last out-of-range ADC count, for diagnostics
        self._throttles = {kind: LogThrottle() for kind in
                           ("restart", "duplicate", "stale", "adc")}
        self._last_stamp_ns = 0
        self._last_valid_at = self._monotonic()
        self._opened_at = self._monotonic()
        self._retry_s = 0.0
        self._next_retry_at = 0.0
        self._ever_opened = False
        self._last_arduino_rx_errors: int | None = None
        self._last_watchdog_mask = 0
        self.identity: codec.IdentityFrame | None = None  # the last identity frame received
        self.identity_refusal = ""        # why the firmware was refused ('' if it was not)
        self._identify_sent_at = -1.0
        self._commands = LegCommands(n_legs)
        self.reconfigure(config, safe_current_a)

    # --- configuration --------------------------------------------------------------
    def reconfigure(self, config: DriverConfig, safe_current_a: list[float]) -> None:
        """Use a new configuration; a changed port or baud reopens the port, a
        changed failsafe configuration is sent to the Arduino again."""
        if len(safe_current_a) != self.n_legs:
            raise ValueError("one safe current per leg")
        with self._lock:
            old = getattr(self, "config", None)
            self.config = config
            self._commands.set_safe(config, safe_current_a)
            self._config_generation += 1
            if old is not None and (old.port != config.port or old.baud != config.baud):
                self._write_failed = OSError(f"port changed to {config.port} at {config.baud} baud")

    def config_frame(self) -> codec.ConfigFrame:
        """The ConfigFrame this link sends (next configuration sequence)."""
        with self._lock:
            return self._commands.config_frame(self.config.watchdog_ms, self.period_us)

    # --- running --------------------------------------------------------------------
    def start(self) -> None:
        """Start the reader thread (it opens the port, with retries)."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="serial_link", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Send every leg to its safe state, stop the thread, close the port."""
        self.disable()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._close()
        with self._lock:
            self.state = LinkState.DISCONNECTED

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._step()
            except Exception as exc:  # never let the reader die: count, log once, go on
                with self._lock:
                    self.counters.internal_errors += 1
                    first = self.counters.internal_errors == 1
                if first:
                    self._log("error", f"serial link error: {exc!r} (counted, not repeated)")
                self._stop.wait(0.01)

    def _step(self) -> None:
        """One pass of the reader: (re)open, read, decode, supervise."""
        if self._port is None:
            if not self._try_open():
                return
        failed = self._write_failed
        if failed is not None:
            self._lost(failed)
            return
        try:
            data = serial_io.read_burst(self._port)
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            # (TypeError/AttributeError: pyserial's fd vanished under a concurrent close)
            self._lost(exc)
            return
        rx_ns = self._now_ns()
        if data:
            self._receive(data, rx_ns)
        self._supervise()

    def _try_open(self) -> bool:
        now = self._monotonic()
        if now < self._next_retry_at:
            self._stop.wait(min(0.05, self._next_retry_at - now))
            return False
        config = self.config
        try:
            port = self._serial_factory(config.port, config.baud)
            port.reset_input_buffer()  # stale bytes of before the (re)connection
        except (serial.SerialException, OSError, ValueError) as exc:
            with self._lock:
                self.counters.open_failures += 1
                first = self._retry_s == 0.0
                self._retry_s = (config.reconnect_initial_s if first
                                 else min(config.reconnect_max_s, 2.0 * self._retry_s))
                self._next_retry_at = self._monotonic() + self._retry_s
                message = str(exc)
                changed = message != self.last_error
                self.last_error = message
            if first or changed:
                self._log("error", f"cannot open {config.port}: {message}; retrying "
                                   f"(backoff {config.reconnect_initial_s:g} s doubling to "
                                   f"{config.reconnect_max_s:g} s)")
            return False
        with self._lock:
            self._port = port
            self._write_failed = None
            self._decoder.reset()
            self._clock.reset()
            self._last_arduino_rx_errors = None
            self.state = LinkState.IDENTIFYING
            self.identity = None
            self.identity_refusal = ""
            self._opened_at = self._last_valid_at = self._monotonic()
            self._config_sent_generation = -1  # send the configuration again
            if self._ever_opened:
                self.counters.reconnects += 1
            retried = self._retry_s
            self._retry_s = 0.0
            self._ever_opened = True
            self.last_error = ""
        self._log("info", f"opened {config.port} at {config.baud} baud"
                          f"{' (reconnected)' if retried or self.counters.reconnects else ''}"
                          f"; asking the firmware's identity")
        self._send_identify()
        return True

    def _lost(self, exc: Exception) -> None:
        with self._lock:
            self.counters.disconnects += 1
            self.last_error = str(exc)
            self.state = LinkState.DISCONNECTED
            self._retry_s = self.config.reconnect_initial_s
            self._next_retry_at = self._monotonic() + self._retry_s
        self._close()
        self._log("error", f"port {self.config.port} lost: {exc}; the Arduino's watchdog makes "
                           f"the valves safe; reopening (backoff from "
                           f"{self.config.reconnect_initial_s:g} s)")

    def _close(self) -> None:
        with self._write_lock:
            port, self._port = self._port, None
            if port is not None:
                try:
                    port.close()
                except (serial.SerialException, OSError):
                    pass

    # --- receiving ------------------------------------------------------------------
    def _receive(self, data: bytes, rx_ns: int) -> None:
        decoder = self._decoder
        before_crc = decoder.errors["crc"]
        before_framing = sum(decoder.errors.values()) - before_crc
        before_discarded = decoder.bytes_discarded
        frames = decoder.feed(data)
        with self._lock:
            self.counters.crc_failures += decoder.errors["crc"] - before_crc
            self.counters.framing_errors += sum(decoder.errors.values()) - decoder.errors["crc"] \
                - before_framing
            self.counters.bytes_discarded += decoder.bytes_discarded - before_discarded
        for frame in frames:
            if isinstance(frame, codec.IdentityFrame):
                self._on_identity(frame)
                continue
            if not self.identified:
                with self._lock:
                    self.counters.unidentified_frames += 1
                continue
            if not isinstance(frame, codec.SensorFrame) or len(frame.legs) != self.n_legs:
                with self._lock:
                    self.counters.wrong_frames += 1
                    self.last_error = (f"frame with {len(frame.legs)} legs, expected {self.n_legs}"
                                       if isinstance(frame, codec.SensorFrame)
                                       else f"unexpected {type(frame).__name__}")
                continue
            sample = self._accept(frame, rx_ns)
            if sample is None:
                continue
            try:
                self._on_sample(sample)
            except Exception as exc:  # a consumer's bug must not stop the stream (and the failsafe)
                with self._lock:
                    self.counters.consumer_errors += 1
                    first = self.counters.consumer_errors == 1
                if first:
                    self._log("error", f"sample consumer failed: {exc!r} (counted, not repeated)")

    @property
    def identified(self) -> bool:
        """False from the opening of the port until the firmware's identity is taken (and
        while it is refused); see the module."""
        return self.state not in (LinkState.IDENTIFYING, LinkState.REFUSED)

    def _on_identity(self, frame: codec.IdentityFrame) -> None:
        """Check an identity frame; take it (configure) or refuse it (send nothing more)."""
        reason = identity.refusal(frame, n_legs=self.n_legs,
                                  build_id=identity.parse_build_id(self.config.firmware_build_id))
        with self._lock:
            self.counters.identities += 1
            was = self.state
            repeated = reason == self.identity_refusal and was == LinkState.REFUSED
            self.identity = frame
            self.identity_refusal = reason
            if reason:
                self.counters.identities_refused += 1
                self.state = LinkState.REFUSED
            elif was in (LinkState.IDENTIFYING, LinkState.REFUSED):
                self.state = LinkState.WAITING
                self._last_valid_at = self._monotonic()
        if reason:
            if not repeated:
                self._log("error", f"firmware on {self.config.port} refused: {reason}; nothing "
                                   f"but identity requests is sent to it, its valves stay safe")
        elif was in (LinkState.IDENTIFYING, LinkState.REFUSED):
            self._log("info", f"firmware on {self.config.port}: {identity.describe(frame)}")
            self._send_config()

    def _send_identify(self) -> None:
        with self._lock:
            self._identify_sent_at = self._monotonic()
        if not self._write(codec.encode(codec.IdentifyFrame())):
            with self._lock:
                self.counters.identify_requests += 1

    def _accept(self, frame: codec.SensorFrame, rx_ns: int) -> Sample | None:
        config = self.config
        lines: list[tuple[str, str]] = []  # logged once the lock is released
        published: tuple[int, int] | None = None  # (sequence, stamp) of a sample
        with self._lock:
            now_s = self._monotonic()
            last = self._sequence.last_seq
            verdict = self._sequence.verdict(frame, reopened=self.state == LinkState.WAITING)
            if verdict in ("duplicate", "stale"):
                if verdict == "duplicate":
                    self.counters.duplicate_frames += 1
                    what = f"a duplicate sensor frame (sequence {frame.seq} and t_us again)"
                else:
                    self.counters.stale_frames += 1
                    what = (f"a stale sensor frame (sequence {frame.seq} after {last} from a "
                            f"configured Arduino: not a restart)")
                quiet = self._throttles[verdict].due(now_s)
                if quiet is not None:
                    lines.append(("warn", f"dropped {what}{more(quiet)}"))
                needs_config = False
            else:
                configured = bool(frame.status & codec.STATUS_CONFIGURED)
                if verdict == "restart":
                    # New epoch: the published sequence goes on from the last one.
                    self.counters.arduino_resets += 1
                    self._clock.reset()
                    self._last_arduino_rx_errors = None
                    quiet = self._throttles["restart"].due(now_s)
                    if quiet is not None:
                        how = "configured" if configured else "not configured: configuring it"
                        lines.append(("warn", f"the Arduino restarted (sequence {last} -> "
                                              f"{frame.seq}, {how}): stamps re-anchored, the "
                                              f"published sequence goes on{more(quiet)}"))
                elif verdict == "gap":
                    self.counters.sequence_gaps += 1
                    self.counters.frames_lost += self._sequence.lost(frame)
                sequence = self._sequence.accept(frame, verdict)
                stamp = self._clock.stamp(frame.t_us, rx_ns, self._last_stamp_ns + 1)
                if stamp <= self._last_stamp_ns:
                    stamp = self._last_stamp_ns + 1  # (an Arduino clock that went backwards)
                self._last_stamp_ns = stamp
                if self._clock.lateness_ns(stamp, rx_ns) > config.late_frame_ms * 1e6:
                    self.counters.late_frames += 1
                if frame.status & codec.STATUS_OVERRUN:
                    self.counters.overruns += 1
                tripped = frame.watchdog_mask & ~self._last_watchdog_mask
                self.counters.watchdog_trips += bin(tripped & ((1 << self.n_legs) - 1)).count("1")
                self._last_watchdog_mask = frame.watchdog_mask
                if self._last_arduino_rx_errors is not None:
                    self.counters.arduino_rx_errors += (frame.rx_errors
                                                        - self._last_arduino_rx_errors) & 0xFFFF
                self._last_arduino_rx_errors = frame.rx_errors
                if self.state != LinkState.STREAMING:
                    if self.state == LinkState.STALLED:
                        gap_ms = (now_s - self._last_valid_at) * 1e3
                        lines.append(("info", f"stream resumed after {gap_ms:.0f} ms without "
                                              f"frames"))
                    self.state = LinkState.STREAMING
                # A frame with an impossible count still tells the Arduino's state (its
                # CRC is right): the link streams, but the frame is no sample.
                self._last_valid_at = now_s
                self.last_frame = frame
                needs_config = not configured
                refused = adc_out_of_range(frame.legs, config.adc_bits)
                if refused:
                    self.counters.adc_out_of_range += 1
                    self.last_refused = refused
                    quiet = self._throttles["adc"].due(now_s)
                    if quiet is not None:
                        lines.append(("error", f"sensor frame {frame.seq} refused, not published: "
                                               f"{refused}{more(quiet)}"))
                else:
                    self.counters.frames += 1
                    published = sequence, stamp
        for level, line in lines:
            self._log(level, line)
        if needs_config:
            self._send_config(retry=True)
        if published is None:
            return None
        legs = tuple(config.calibration[i].to_si(counts) for i, counts in enumerate(frame.legs))
        return Sample(published[0], published[1], legs, frame, rx_ns)

    def _supervise(self) -> None:
        now = self._monotonic()
        with self._lock:
            timed_out = (self.state == LinkState.IDENTIFYING and now - self._opened_at
                         > self.config.identity_timeout_ms * 1e-3)
            if timed_out:
                self.state = LinkState.REFUSED
                self.identity_refusal = (f"no identity frame within "
                                         f"{self.config.identity_timeout_ms:g} ms (a firmware "
                                         f"without one, or none running: flash it)")
            ask = (self.identity is None and self.state in (LinkState.IDENTIFYING,
                                                            LinkState.REFUSED)
                   and now - self._identify_sent_at >= IDENTIFY_RETRY_S)
        if timed_out:
            self._log("error", f"firmware on {self.config.port} refused: {self.identity_refusal};"
                               f" still asking, nothing else is sent, its valves stay safe")
        if ask and self._port is not None:
            self._send_identify()
        with self._lock:
            if self.state in (LinkState.WAITING, LinkState.STREAMING) and \
                    now - self._last_valid_at > self.config.stall_timeout_ms * 1e-3:
                self.state = LinkState.STALLED
                self.counters.stalls += 1
                stalled = True
            else:
                stalled = False
            changed = self._config_sent_generation != self._config_generation and self.identified
        if stalled:
            self._log("error", f"no valid frame from {self.config.port} for "
                               f"{self.config.stall_timeout_ms:g} ms: stream stalled")
        if changed and self._port is not None:
            self._send_config()

    # --- sending --------------------------------------------------------------------
    def _write(self, data: bytes) -> str:
        """Send ``data``; '' if all of it was written, else why not ('no port',
        'write timeout': no room for the rest within ``write_timeout``, 'write failed')."""
        with self._write_lock:
            port = self._port
            if port is None:
                return "no port"
            try:
                serial_io.write_all(port, data)
                return ""
            except serial.SerialTimeoutException:
                with self._lock:
                    self.counters.write_errors += 1
                return "write timeout"
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                with self._lock:
                    self.counters.write_errors += 1
                self._write_failed = exc  # the reader thread reconnects
                return "write failed"

    def _send_config(self, retry: bool = False) -> None:
        now = self._monotonic()
        with self._lock:
            if not self.identified:
                return  # an unknown firmware gets nothing but identity requests
            if retry and now - self._config_sent_at < CONFIG_RETRY_S:
                return
            self._config_sent_at = now
            generation = self._config_generation
        if not self._write(codec.encode(self.config_frame())):
            with self._lock:
                self.counters.configs_sent += 1
                self._config_sent_generation = generation

    def command(self, leg: int, current_a: float, enable: bool, sequence: int, fresh: bool = True) -> str:
        """Send leg ``leg``'s valve command now.

        Parameters
        ----------
        leg : int
            Leg slot (index into the ``legs`` parameter).
        current_a : float
            Valve current (A), as ValveCommand.valve_current_a.
        enable : bool
            False: the leg goes to its safe state.
        sequence : int
            Published sequence of the sample this command answers.
        fresh : bool
            False: enable bit set, fresh bit clear: a stale set-point the
            Arduino must not apply (:mod:`hipwalk_driver.core.rig_check`).

        Returns
        -------
        str
            '' if sent as asked; 'non-finite' (the leg was sent to its safe
            state instead), 'clamped' (the current was limited), or why
            nothing was sent: 'unidentified' (the firmware's identity was not
            taken), 'no port', 'write timeout' (the port had no room for the
            frame within its write timeout), 'write failed' (the port is lost).
        """
        value, problem = sanitize_current(current_a, self.config)
        with self._lock:
            if not self.identified:
                self.counters.commands_unsent += 1
                return "unidentified"
            config = self.config
            if value is None:
                self.counters.commands_invalid += 1
                enable = False
            elif problem:
                self.counters.commands_clamped += 1
            self._commands.set(leg, value, enable, self._monotonic() if enable and fresh else None)
            frame = self._commands.frame((1 << leg) if enable and fresh else 0,
                                         self._sequence.wire_seq(sequence), config)
        unsent = self._write(codec.encode(frame))
        if unsent:
            with self._lock:
                self.counters.commands_unsent += 1
            return problem or unsent
        with self._lock:
            self.counters.commands_sent += 1
        return problem

    def disable(self) -> bool:
        """Every leg to its safe state now (enable bits cleared); False if no port is open."""
        with self._lock:
            self._commands.disable_all()
            if not self.identified:
                return False  # nothing to an unknown firmware (it holds its valves safe)
            frame = self._commands.frame(0, self._sequence.wire_seq(self._sequence.last_published
                                                                    or 0), self.config)
        return self._write(codec.encode(frame)) == ""

    # --- health ---------------------------------------------------------------------
    def snapshot(self) -> LinkSnapshot:
        """A consistent copy of the state and counters (for diagnostics)."""
        with self._lock:
            now = self._monotonic()
            return LinkSnapshot(
                state=self.state, port=self.config.port, baud=self.config.baud,
                counters=replace(self.counters), last_error=self.last_error,
                last_frame=self.last_frame, last_refused=self.last_refused,
                since_valid_ms=(now - self._last_valid_at) * 1e3,
                retry_s=self._retry_s,
                enabled=tuple(self._commands.enabled),
                command_current_a=tuple(self._commands.current_a),
                command_age_ms=tuple(None if t is None else (now - t) * 1e3
                                     for t in self._commands.at_s),
                clock_offset_ms=(None if self._clock.min_delay_ns is None
                                 else self._clock.min_delay_ns * 1e-6),
                monotonic_s=now, identity=self.identity,
                identity_refusal=self.identity_refusal)
