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
  (:func:`hipwalk_driver.core.identity.refusal`: the host's protocol version,
  this link's leg count, and ``driver.firmware_build_id`` when set). A
  refused identity, or none within ``driver.identity_timeout_ms``, leaves the
  link REFUSED: no configuration and no command is ever sent, so the
  firmware keeps every valve at its safe state (unconfigured, it ignores
  commands), and the diagnostics say why (ERROR). Sensor frames are not
  published until the identity is taken. An identity frame arriving later
  (the Arduino's boot) is checked again.

* Every valid sensor frame becomes a :class:`Sample` (SI values through the
  calibration, a ROS-time stamp, the published sequence) handed to
  ``on_sample`` in the reader thread, unless it is refused: a duplicate
  (the previous frame's ``seq`` and ``t_us`` again), a stale frame (``seq``
  going back while the Arduino says it is configured: not a restart), or a
  frame with an ADC count outside ``0 .. 2^adc_bits - 1`` (no sensor
  reading, so no sample; its header still counts). Each is counted, and
  logged at most once per :data:`LOG_THROTTLE_S`.
* After every (re)open, and whenever a frame says the Arduino is not
  configured (it was reset), the :class:`~hipwalk_driver.core.codec.ConfigFrame`
  (watchdog, period, safe set-points and limits per leg) is sent.
* :meth:`SerialLink.command` turns one leg's valve current into a command
  frame at once: a NaN or infinite current is never sent (that leg goes to
  its safe state), an out-of-range one is clamped to the command limits.
* :meth:`SerialLink.disable` sends every leg to its safe state now.
* Counters (CRC failures, framing errors, sequence gaps, late frames,
  stalls, reconnects, refused commands, ...) feed :func:`diagnose`, which
  gives OK/WARN/ERROR reports for ``/diagnostics``.

Sequence numbers (:meth:`SerialLink._sequence_verdict`): the Arduino's
``seq`` counts +1 per frame from 0 at its reset, modulo 2^32. A step of
1 is the next frame; a step forward (modulo 2^32, less than 2^31) is a gap
of lost frames; a restart is recognised by the Arduino's own signal, a
frame without STATUS_CONFIGURED whose ``seq`` does not follow, after
configured frames (or going back); anything else that does not follow is
stale. The published sequence is ``seq`` plus an epoch offset, modulo 2^32
as ``HipSensors.sequence`` (uint32): +1 per frame, wrapping from 2^32 - 1
to 0 like the Arduino's own counter; at a restart it continues at the last
published + 1.

Time stamps (:class:`ArduinoClock`): the Arduino's 32-bit microsecond clock
is unwrapped (differences modulo 2^32) and mapped onto ROS time with an
offset fixed at the first frame after each (re)connection: stamp = ROS time
at which that first frame was received + (Arduino time since it). Stamps
are therefore exactly one period apart (the Arduino's crystal is the time
base of the control loop) and strictly increasing across reconnections.
The offset includes the first frame's transport delay; how much later each
frame arrives than the least delay seen is its lateness (late frames).
"""
from __future__ import annotations

import enum
import os
import select
import threading
import time
from dataclasses import dataclass, field, fields, replace
from typing import Callable

import serial

from hipwalk_control.core import safety
from hipwalk_driver.core import codec, identity
from hipwalk_driver.core.calibration import SENSORS, DriverConfig, sanitize_current

_U32 = 0xFFFFFFFF
#: A sequence step (modulo 2^32) this large or larger goes back, a smaller one forward.
_HALF = 1 << 31
#: A frame that says "not configured" triggers a ConfigFrame at most this often (s).
CONFIG_RETRY_S = 0.05
#: A log line about refused frames (they can come at the frame rate) at most this often (s).
LOG_THROTTLE_S = 1.0
#: Consecutive stale frames counting up by one from each other that make the link
#: follow them (0.1 s at 1 kHz): the Arduino restarted and was configured again
#: before a frame of its unconfigured start got through (see _sequence_verdict).
RESYNC_FRAMES = 100
#: While no identity frame has arrived, the request is sent again this often (s).
IDENTIFY_RETRY_S = 0.2

OK, WARN, ERROR = 0, 1, 2  # the levels of diagnostic_msgs/DiagnosticStatus


class LinkState(str, enum.Enum):
    DISCONNECTED = "disconnected"  # port not open; retrying with backoff
    IDENTIFYING = "identifying"    # port open, waiting for the firmware's identity frame
    REFUSED = "refused"            # the firmware's identity refused (or none came): nothing sent
    WAITING = "waiting"            # port open, identity taken, no valid frame yet
    STREAMING = "streaming"        # valid frames arriving
    STALLED = "stalled"            # port open, no valid frame for stall_timeout_ms


@dataclass(frozen=True)
class Sample:
    """One sensor frame, converted."""

    sequence: int                    # published sequence (HipSensors.sequence)
    stamp_ns: int                    # ROS time of the sample
    legs: tuple[tuple[float, float, float, float], ...]  # per leg (p1 Pa, p2 Pa, piston m, knee rad)
    frame: codec.SensorFrame
    rx_ns: int                       # ROS time at which it was received


class ArduinoClock:
    """Arduino microseconds -> ROS nanoseconds (see the module docstring)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the anchor: the next frame starts a new epoch (after a reconnect or reset)."""
        self._anchor_ns: int | None = None
        self._elapsed_us = 0
        self._last_us = 0
        self.min_delay_ns: int | None = None

    def stamp(self, t_us: int, rx_ns: int, not_before_ns: int = 0) -> int:
        """ROS time of an Arduino timestamp ``t_us`` received at ``rx_ns``.

        ``not_before_ns``: a new epoch's first stamp is at least this (so stamps
        keep increasing across a reconnection).
        """
        if self._anchor_ns is None:
            self._anchor_ns = max(rx_ns, not_before_ns)
            self._elapsed_us = 0
        else:
            self._elapsed_us += (t_us - self._last_us) & _U32
        self._last_us = t_us
        stamp = self._anchor_ns + self._elapsed_us * 1000
        delay = rx_ns - stamp
        if self.min_delay_ns is None or delay < self.min_delay_ns:
            self.min_delay_ns = delay
        return stamp

    def lateness_ns(self, stamp_ns: int, rx_ns: int) -> int:
        """How much later than the least delay seen this frame arrived (ns, >= 0)."""
        return rx_ns - stamp_ns - (self.min_delay_ns or 0)


class LogThrottle:
    """At most one log line per ``period_s`` for a message that can repeat at the frame rate.

    The first occurrence is logged at once; later ones within ``period_s`` of
    the last line are only counted, and the next line says how many there were.
    """

    def __init__(self, period_s: float = LOG_THROTTLE_S) -> None:
        self._period_s = period_s
        self._last_s: float | None = None
        self._quiet = 0

    def due(self, now_s: float) -> int | None:
        """None: stay quiet (counted); else log now, after this many quiet occurrences."""
        if self._last_s is not None and 0.0 <= now_s - self._last_s < self._period_s:
            self._quiet += 1
            return None
        self._last_s = now_s
        quiet, self._quiet = self._quiet, 0
        return quiet


def _more(quiet: int) -> str:
    """The suffix of a throttled line: how many occurrences were not logged."""
    return f" ({quiet} more since the last such line)" if quiet else ""


@dataclass
class LinkCounters:
    """Cumulative counters of one link (since the driver started)."""

    frames: int = 0                 # sensor frames published as samples
    crc_failures: int = 0
    framing_errors: int = 0         # COBS, length, version or type errors
    bytes_discarded: int = 0
    wrong_frames: int = 0           # valid frames of the wrong kind or leg count
    sequence_gaps: int = 0          # gaps in the sequence (each one or more lost frames)
    frames_lost: int = 0            # frames missing in those gaps (seq steps modulo 2^32)
    duplicate_frames: int = 0       # the previous frame's seq and t_us again: dropped
    stale_frames: int = 0           # seq not following while configured (not a restart): dropped
    adc_out_of_range: int = 0       # frames with an ADC count above 2^adc_bits - 1: not published
    late_frames: int = 0
    overruns: int = 0               # frames with the Arduino's OVERRUN flag
    stalls: int = 0
    disconnects: int = 0            # port lost (unplugged, read/write error)
    reconnects: int = 0             # port opened again after a loss
    open_failures: int = 0
    arduino_resets: int = 0         # the Arduino restarted (unconfigured again, seq not following)
    configs_sent: int = 0
    commands_sent: int = 0
    commands_invalid: int = 0       # NaN/inf current: leg sent to its safe state instead
    commands_clamped: int = 0
    commands_unsent: int = 0        # not written: no port open, or a write timeout or failure
    write_errors: int = 0
    watchdog_trips: int = 0         # legs the Arduino made safe by its watchdog
    arduino_rx_errors: int = 0      # frames the Arduino refused (its own counter, since its reset)
    consumer_errors: int = 0        # exceptions raised by on_sample
    internal_errors: int = 0        # unexpected exceptions in the reader thread
    identify_requests: int = 0      # IdentifyFrames sent
    identities: int = 0             # IdentityFrames received
    identities_refused: int = 0     # ... of which refused (another version, build or leg count)
    unidentified_frames: int = 0    # sensor frames before the identity was taken: not published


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
        self._serial_factory = serial_factory or self._open_serial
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
        self._heartbeat = 0
        self._config_seq = 0
        self._config_generation = 0
        self._config_sent_generation = -1
        self._config_sent_at = -1.0
        self._epoch_base = 0
        self._last_arduino_seq: int | None = None
        self._last_t_us: int | None = None
        self._last_configured = False     # the last accepted frame had STATUS_CONFIGURED
        self._stale_run = 0               # consecutive stale frames, each +1 from the one before
        self._stale_run_seq = 0
        self._last_published: int | None = None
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
        self._enabled = [False] * n_legs
        self._command_current = [None] * n_legs   # last current sent per leg (A), None: safe
        self._command_at = [None] * n_legs        # link clock (s) of the last fresh command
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
            self._safe_counts = []
            legs = []
            for i in range(self.n_legs):
                low, high = config.dac_range(i)
                safe = config.calibration[i].valve.to_counts(safe_current_a[i], config.dac_bits)
                if not low <= safe <= high:
                    raise ValueError(f"leg {i}: the safe valve current {safe_current_a[i]} A "
                                     f"({safe} counts) is outside the command limits")
                self._safe_counts.append(safe)
                legs.append((safe, low, high))
            self._config_frame_legs = tuple(legs)
            self._config_generation += 1
            if old is not None and (old.port != config.port or old.baud != config.baud):
                self._write_failed = OSError(f"port changed to {config.port} at {config.baud} baud")

    def config_frame(self) -> codec.ConfigFrame:
        """The ConfigFrame this link sends (next configuration sequence)."""
        with self._lock:
            self._config_seq = (self._config_seq + 1) & _U32
            return codec.ConfigFrame(self._config_seq, self.config.watchdog_ms, self.period_us,
                                     self._config_frame_legs)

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

    def _open_serial(self, port: str, baud: int) -> serial.Serial:
        # exclusive: a second driver on the same port fails instead of stealing bytes;
        # write_timeout: a stuck port never blocks the ROS executor for long.
        return serial.Serial(port=port, baudrate=baud, timeout=0.01, write_timeout=0.01,
                             exclusive=True)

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
            data = self._read(self._port)
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            # (TypeError/AttributeError: pyserial's fd vanished under a concurrent close)
            self._lost(exc)
            return
        rx_ns = self._now_ns()
        if data:
            self._receive(data, rx_ns)
        self._supervise()

    @staticmethod
    def _read(port) -> bytes:
        """Whatever has arrived (waiting up to the port's timeout for the first byte)."""
        fd = getattr(port, "fd", None)
        if not isinstance(fd, int):
            return port.read(port.in_waiting or 1)
        # POSIX fast path: one select and one read per burst, instead of pyserial's
        # read(1) + read(rest) (the driver reads 1000 frames a second).
        ready, _, _ = select.select([fd], [], [], port.timeout)
        if not ready:
            return b""
        data = os.read(fd, 4096)
        if not data:  # readable but empty: the device is gone (as pyserial reports it)
            raise serial.SerialException("device reports readiness to read but returned no "
                                         "data (device disconnected?)")
        return data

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

    def _sequence_verdict(self, frame: codec.SensorFrame) -> str:
        """What ``frame`` is to the stream, by its ``seq`` and status (lock held).

        'first' (no frame before), 'next' (+1), 'gap' (forward by more: frames
        lost), 'resumed' (forward, the first frame after the port was opened
        again: the outage's frames are not counted as lost), 'restart',
        'duplicate' (the last accepted frame's ``seq`` and ``t_us`` again) or
        'stale'. Steps are modulo 2^32 (the counter wraps); one of 2^31 or more
        goes back.

        A restart is recognised by the Arduino's own signal: after a reset
        STATUS_CONFIGURED is clear and ``seq`` starts again at 0. So a frame
        without the flag whose ``seq`` does not follow is a restart if the
        frame before it was configured or its ``seq`` went back (forward, after
        unconfigured frames: frames lost before the configuration took). While
        the Arduino says it is configured, a ``seq`` that does not follow is no
        restart: stale (a replayed or stuck buffer), dropped. Two exceptions,
        for a configured frame that goes back: the first frame after the port
        was opened again (the input was flushed at the opening, so it cannot
        be stale, and the configuration sent then may have reached a restarted
        Arduino before its first frame did), and :data:`RESYNC_FRAMES` stale
        frames in a row each +1 from the one before (the Arduino was configured
        again before any of its unconfigured frames got through, e.g. by a
        changed configuration sent while it restarted): both are restarts.
        """
        last = self._last_arduino_seq
        if last is None:
            return "first"
        step = (frame.seq - last) & _U32
        if step == 0 and frame.t_us == self._last_t_us:
            return "duplicate"
        if step == 1:
            return "next"
        back = step == 0 or step >= _HALF
        if not frame.status & codec.STATUS_CONFIGURED:
            if self._last_configured or back:
                return "restart"
        elif back and self.state != LinkState.WAITING:
            if self._stale_run and frame.seq == (self._stale_run_seq + 1) & _U32:
                self._stale_run += 1
            else:
                self._stale_run = 1
            self._stale_run_seq = frame.seq
            return "restart" if self._stale_run >= RESYNC_FRAMES else "stale"
        elif back:
            return "restart"
        return "resumed" if self.state == LinkState.WAITING else "gap"

    @staticmethod
    def _out_of_range(frame: codec.SensorFrame, adc_bits: int) -> str:
        """'' if every ADC count of ``frame`` is in 0 .. 2^adc_bits - 1, else the first one
        that is not (a count the ADC cannot give: no sensor reading, never converted)."""
        top = (1 << adc_bits) - 1
        if max(map(max, frame.legs)) <= top:
            return ""
        for i, counts in enumerate(frame.legs):
            for name, count in zip(SENSORS, counts):
                if count > top:
                    return f"leg {i} {name} count {count} outside the {adc_bits}-bit ADC " \
                           f"range 0..{top}"
        return ""  # (not reached)

    def _accept(self, frame: codec.SensorFrame, rx_ns: int) -> Sample | None:
        config = self.config
        lines: list[tuple[str, str]] = []  # logged once the lock is released
        published: tuple[int, int] | None = None  # (sequence, stamp) of a sample
        with self._lock:
            now_s = self._monotonic()
            last = self._last_arduino_seq
            verdict = self._sequence_verdict(frame)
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
                    lines.append(("warn", f"dropped {what}{_more(quiet)}"))
                needs_config = False
            else:
                self._stale_run = 0
                configured = bool(frame.status & codec.STATUS_CONFIGURED)
                if verdict == "restart":
                    # New epoch: the published sequence goes on from the last one.
                    self.counters.arduino_resets += 1
                    self._clock.reset()
                    self._epoch_base = ((self._last_published or 0) + 1 - frame.seq) & _U32
                    self._last_arduino_rx_errors = None
                    quiet = self._throttles["restart"].due(now_s)
                    if quiet is not None:
                        how = "configured" if configured else "not configured: configuring it"
                        lines.append(("warn", f"the Arduino restarted (sequence {last} -> "
                                              f"{frame.seq}, {how}): stamps re-anchored, the "
                                              f"published sequence goes on{_more(quiet)}"))
                elif verdict == "gap":
                    self.counters.sequence_gaps += 1
                    self.counters.frames_lost += (frame.seq - last - 1) & _U32
                self._last_arduino_seq = frame.seq
                self._last_t_us = frame.t_us
                self._last_configured = configured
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
                sequence = (self._epoch_base + frame.seq) & _U32
                self._last_published = sequence
                needs_config = not configured
                refused = self._out_of_range(frame, config.adc_bits)
                if refused:
                    self.counters.adc_out_of_range += 1
                    self.last_refused = refused
                    quiet = self._throttles["adc"].due(now_s)
                    if quiet is not None:
                        lines.append(("error", f"sensor frame {frame.seq} refused, not published: "
                                               f"{refused}{_more(quiet)}"))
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
                self._write_all(port, data)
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

    @staticmethod
    def _write_all(port, data: bytes) -> None:
        """Write every byte, waiting up to the port's ``write_timeout`` for room.

        Not ``Serial.write`` on POSIX: pyserial 3.5 raises its write timeout
        when the clock has run out after a write that took every byte (it
        checks the deadline after ``os.write``), so a thread descheduled for
        10 ms on a loaded machine reported a frame it had sent as unsent
        (seen in the suite under load). Here only a port that has no room
        for the rest within the timeout is a timeout.
        """
        fd = getattr(port, "fd", None)
        if not isinstance(fd, int):
            port.write(data)
            return
        view = memoryview(data)
        timeout_s = port.write_timeout  # None: wait as long as it takes
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            try:
                view = view[os.write(fd, view):]
            except BlockingIOError:  # (pyserial opens the port non-blocking)
                pass
            if not view:
                return
            left_s = None if deadline is None else max(0.0, deadline - time.monotonic())
            if not select.select([], [fd], [], left_s)[1]:
                raise serial.SerialTimeoutException("Write timeout")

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

    def command(self, leg: int, current_a: float, enable: bool, sequence: int) -> str:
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
            self._enabled[leg] = bool(enable)
            self._command_current[leg] = value if enable else None
            if enable:
                self._command_at[leg] = self._monotonic()
            frame = self._command_frame(fresh_mask=(1 << leg) if enable else 0,
                                        sequence=sequence, config=config)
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
            self._enabled = [False] * self.n_legs
            self._command_current = [None] * self.n_legs
            if not self.identified:
                return False  # nothing to an unknown firmware (it holds its valves safe)
            frame = self._command_frame(fresh_mask=0, sequence=self._last_published or 0,
                                        config=self.config)
        return self._write(codec.encode(frame)) == ""

    def _command_frame(self, fresh_mask: int, sequence: int, config: DriverConfig
                       ) -> codec.CommandFrame:
        self._heartbeat = (self._heartbeat + 1) & 0xFF
        setpoints = []
        enable_mask = 0
        for i in range(self.n_legs):
            current = self._command_current[i]
            if self._enabled[i] and current is not None:
                low, high = config.dac_range(i)
                counts = config.calibration[i].valve.to_counts(current, config.dac_bits)
                setpoints.append(min(high, max(low, counts)))
                enable_mask |= 1 << i
            else:
                setpoints.append(self._safe_counts[i])
        return codec.CommandFrame(seq=(sequence - self._epoch_base) & _U32,
                                  heartbeat=self._heartbeat, enable_mask=enable_mask,
                                  fresh_mask=fresh_mask & enable_mask, setpoints=tuple(setpoints))

    # --- health ---------------------------------------------------------------------
    def snapshot(self) -> "LinkSnapshot":
        """A consistent copy of the state and counters (for diagnostics)."""
        with self._lock:
            now = self._monotonic()
            return LinkSnapshot(
                state=self.state, port=self.config.port, baud=self.config.baud,
                counters=replace(self.counters), last_error=self.last_error,
                last_frame=self.last_frame, last_refused=self.last_refused,
                since_valid_ms=(now - self._last_valid_at) * 1e3,
                retry_s=self._retry_s,
                enabled=tuple(self._enabled),
                command_current_a=tuple(self._command_current),
                command_age_ms=tuple(None if t is None else (now - t) * 1e3
                                     for t in self._command_at),
                clock_offset_ms=(None if self._clock.min_delay_ns is None
                                 else self._clock.min_delay_ns * 1e-6),
                monotonic_s=now, identity=self.identity,
                identity_refusal=self.identity_refusal)


@dataclass(frozen=True)
class LinkSnapshot:
    state: LinkState
    port: str
    baud: int
    counters: LinkCounters
    last_error: str
    last_frame: codec.SensorFrame | None
    since_valid_ms: float
    retry_s: float
    enabled: tuple[bool, ...]
    command_current_a: tuple[float | None, ...]
    command_age_ms: tuple[float | None, ...]
    clock_offset_ms: float | None
    monotonic_s: float = 0.0
    last_refused: str = ""          # the last out-of-range ADC count (SerialLink.last_refused)
    identity: codec.IdentityFrame | None = None  # the firmware's last identity frame
    identity_refusal: str = ""      # why it was refused (SerialLink.identity_refusal)


@dataclass(frozen=True)
class Report:
    """One DiagnosticStatus to be: level (OK/WARN/ERROR), message, key-values."""

    name: str
    level: int
    message: str
    values: tuple[tuple[str, str], ...] = field(default_factory=tuple)


def diagnose(now: LinkSnapshot, before: LinkSnapshot | None, config: DriverConfig,
             legs: list[str], active: bool, node_name: str = "arduino_driver",
             estopped: bool = False) -> list[Report]:
    """Diagnostics of the link (one report) and of each leg's valve (one each).

    Levels: ERROR when no sensor data flows (port closed or lost, stream
    stalled, the Arduino refusing its configuration, frames of the wrong leg
    count, every frame of the window refused for an out-of-range ADC count);
    WARN when, within the window since ``before``, frames were corrupted (CRC
    or framing), lost (sequence gaps), late (more than
    ``late_warn_fraction``), refused for an out-of-range ADC count, dropped as
    duplicates or stale, or the Arduino reported refused frames or missed
    samples or restarted; OK otherwise. A valve is WARN when the driver is
    active but the Arduino holds it safe (watchdog expired, or its commands
    were NaN/inf), ERROR while the e-stop is latched (``estopped``).
    """
    c = now.counters
    w = {f.name: getattr(c, f.name) - (getattr(before.counters, f.name) if before else 0)
         for f in fields(LinkCounters)}
    frame = now.last_frame
    problems: list[str] = []
    level = OK
    if now.state == LinkState.DISCONNECTED:
        level = ERROR
        problems.append(f"port {now.port} not open: {now.last_error or 'opening'}"
                        f"{f'; retrying every {now.retry_s:g} s' if now.retry_s else ''}")
    elif now.state == LinkState.STALLED:
        level = ERROR
        problems.append(f"stream stalled: no valid frame for {now.since_valid_ms:.0f} ms")
    elif now.state == LinkState.WAITING:
        problems.append("port open, waiting for the first frame")
        level = WARN
    elif now.state == LinkState.IDENTIFYING:
        problems.append("port open, waiting for the firmware's identity")
        level = WARN
    elif now.state == LinkState.REFUSED:
        level = ERROR
        problems.append(f"firmware refused: {now.identity_refusal}; nothing but identity "
                        f"requests is sent to it, its valves stay safe")
    if w["wrong_frames"]:
        level = ERROR
        problems.append(f"{w['wrong_frames']} frame(s) refused: {now.last_error}")
    if frame is not None and now.state == LinkState.STREAMING \
            and not frame.status & codec.STATUS_CONFIGURED:
        level = ERROR
        problems.append("the Arduino is not configured (configuration refused?)")
    if w["adc_out_of_range"] and not w["frames"] and now.state == LinkState.STREAMING:
        level = ERROR
        problems.append(f"no sample published: {w['adc_out_of_range']} frame(s) refused, ADC "
                        f"count out of range ({now.last_refused})")
    window_frames = max(1, w["frames"])
    warn_parts = []
    if w["adc_out_of_range"] and (w["frames"] or now.state != LinkState.STREAMING):
        warn_parts.append(f"{w['adc_out_of_range']} frame(s) refused, ADC count out of range "
                          f"({now.last_refused})")
    if w["duplicate_frames"] or w["stale_frames"]:
        warn_parts.append(f"{w['duplicate_frames']} duplicate and {w['stale_frames']} stale "
                          f"frame(s) dropped")
    if w["arduino_resets"]:
        warn_parts.append(f"the Arduino restarted {w['arduino_resets']} time(s)")
    if w["crc_failures"] or w["framing_errors"]:
        warn_parts.append(f"{w['crc_failures']} CRC failure(s), {w['framing_errors']} framing "
                          f"error(s)")
    if w["sequence_gaps"]:
        warn_parts.append(f"{w['frames_lost']} frame(s) lost in {w['sequence_gaps']} gap(s)")
    if w["late_frames"] > config.late_warn_fraction * window_frames:
        warn_parts.append(f"{w['late_frames']} late frame(s) (> {config.late_frame_ms:g} ms)")
    if w["arduino_rx_errors"]:
        warn_parts.append(f"the Arduino refused {w['arduino_rx_errors']} frame(s)")
    if w["overruns"]:
        warn_parts.append(f"the Arduino missed samples {w['overruns']} time(s)")
    if w["disconnects"] or w["stalls"]:
        warn_parts.append(f"{w['disconnects']} disconnection(s), {w['stalls']} stall(s)")
    if warn_parts:
        level = max(level, WARN)
        problems += warn_parts
    message = "; ".join(problems) or "streaming"
    values = [("state", now.state.value), ("port", now.port), ("baud", str(now.baud))]
    values += [(f.name, str(getattr(c, f.name))) for f in fields(LinkCounters)]
    values += [(f"window_{k}", str(w[k])) for k in ("frames", "crc_failures", "framing_errors",
                                                    "frames_lost", "late_frames",
                                                    "duplicate_frames", "stale_frames",
                                                    "adc_out_of_range", "arduino_resets")]
    if now.last_refused:
        values.append(("last_adc_out_of_range", now.last_refused))
    if now.identity is not None:
        values += [("firmware_protocol_version", str(now.identity.version)),
                   ("firmware_board", codec.BOARD_NAMES.get(now.identity.board,
                                                            str(now.identity.board))),
                   ("firmware_legs", str(now.identity.n_legs)),
                   ("firmware_build_id", identity.format_build_id(now.identity.build_id))]
    if now.identity_refusal:
        values.append(("firmware_refused", now.identity_refusal))
    values.append(("ms_since_last_valid_frame", f"{now.since_valid_ms:.1f}"))
    if now.clock_offset_ms is not None:
        # Least (receive - stamp) seen: drifts when the Arduino's crystal and the host clock differ.
        values.append(("clock_least_delay_ms", f"{now.clock_offset_ms:.3f}"))
    if frame is not None:
        values += [("arduino_sequence", str(frame.seq)), ("arduino_t_us", str(frame.t_us)),
                   ("arduino_status", f"0x{frame.status:02x}")]
    reports = [Report(f"{node_name}: serial link", level, message, tuple(values))]
    for i, leg in enumerate(legs):
        bit = 1 << i
        name = f"{node_name}: {leg or 'hip'} valve"
        current = now.command_current_a[i] if i < len(now.command_current_a) else None
        age = now.command_age_ms[i] if i < len(now.command_age_ms) else None
        leg_values = [("estop", str(estopped)), ("enabled", str(now.enabled[i])),
                      ("command_current_a", "none" if current is None else f"{current:.6f}"),
                      ("ms_since_last_command", "none" if age is None else f"{age:.1f}")]
        if frame is None or now.state != LinkState.STREAMING:
            reports.append(Report(name, ERROR if active else WARN,
                                  "valve state unknown (no data); the Arduino's watchdog holds "
                                  "it safe when commands stop", tuple(leg_values)))
            continue
        safe = bool(frame.safe_mask & bit)
        watchdog = bool(frame.watchdog_mask & bit)
        leg_values += [("safe", str(safe)), ("watchdog_expired", str(watchdog))]
        if estopped:
            level, reason = ERROR, safety.ESTOP
        elif not safe:
            level, reason = OK, safety.COMMANDED
        elif not active:
            reports.append(Report(name, OK, f"{safety.SAFE}: driver inactive", tuple(leg_values)))
            continue
        elif watchdog:
            level, reason = WARN, safety.WATCHDOG
        elif w["commands_invalid"]:
            level, reason = WARN, safety.NON_FINITE
        else:
            reports.append(Report(name, OK, f"{safety.SAFE}: not commanded yet or disabled",
                                  tuple(leg_values)))
            continue
        reports.append(Report(name, level, safety.valve_message(reason, config.watchdog_ms),
                              tuple(leg_values)))
    return reports
