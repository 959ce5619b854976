"""Frame codec of the hipwalk serial protocol, version 1 (docs/PROTOCOL.md).

ROS-free. The byte layout is defined once in docs/PROTOCOL.md and
implemented twice: here (the driver and the emulator) and in
``firmware/hipwalk_arduino/hipwalk_protocol.h`` (the Arduino and the host
test program). ``firmware/test/vectors.txt`` holds shared test vectors both
must reproduce byte for byte.

On the wire every frame is ``COBS(payload + crc) + b"\\x00"``:

* the payload starts with ``version`` and ``type`` bytes; every multi-byte
  field is little-endian (the AVR's order);
* the CRC is CRC-16/CCITT-FALSE of the payload, appended **most significant
  byte first**, so that the CRC of a whole valid frame (payload + CRC) is 0;
* COBS removes every 0x00 from the frame, so 0x00 only ever delimits frames:
  a receiver that lost sync (garbage, a dropped byte) is back in sync at the
  next 0x00, losing at most the frame the damage fell into.

Five frame types: :class:`SensorFrame` (Arduino -> host, one per sample),
:class:`CommandFrame` and :class:`ConfigFrame` (host -> Arduino), and the
two whose layout is the same in every protocol version (decoded whatever
their version byte says): :class:`IdentityFrame` (Arduino -> host, at boot
and on request) and :class:`IdentifyFrame` (host -> Arduino, the request).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Union

PROTOCOL_VERSION = 1
SENSOR_TYPE = 0x53   # 'S'
COMMAND_TYPE = 0x56  # 'V' (valve)
CONFIG_TYPE = 0x43   # 'C'
IDENTITY_TYPE = 0x49  # 'I' (any version)
IDENTIFY_TYPE = 0x51  # 'Q' (any version)
#: IdentityFrame.board: the MCU the firmware was built for.
BOARD_OTHER = 0       # not an AVR build (host test program, emulator)
BOARD_ATMEGA328P = 1  # Uno, Nano
BOARD_ATMEGA2560 = 2  # Mega 2560
BOARD_NAMES = {BOARD_OTHER: "other", BOARD_ATMEGA328P: "atmega328p", BOARD_ATMEGA2560: "atmega2560"}
MAX_LEGS = 4         # legs one frame can carry
DELIMITER = b"\x00"
#: The Arduino refuses a ConfigFrame whose watchdog is longer (a host cannot loosen the failsafe).
WATCHDOG_CEILING_MS = 50

# Sensor frame status flags (SensorFrame.status).
STATUS_CONFIGURED = 0x01   # a valid ConfigFrame was accepted since reset
STATUS_OVERRUN = 0x02      # a sample period was missed since the previous frame
STATUS_RX_OVERFLOW = 0x04  # an over-long incoming frame was discarded since the previous frame

_SENSOR_HEAD = struct.Struct("<BBIIBBBBHI")   # version type seq t_us n_legs status safe wd rx_err cmd_seq
_SENSOR_LEG = struct.Struct("<HHHH")          # p1 p2 piston knee (ADC counts)
_COMMAND_HEAD = struct.Struct("<BBIBBBB")     # version type seq heartbeat enable fresh n_legs
_CONFIG_HEAD = struct.Struct("<BBIHHB")       # version type seq watchdog_ms period_us n_legs
_CONFIG_LEG = struct.Struct("<HHH")           # safe min max (DAC counts)
_IDENTITY = struct.Struct("<BBBBQ")          # version type board n_legs build_id
_IDENTIFY = struct.Struct("<BB")              # version type
_CRC = struct.Struct(">H")

SENSOR_HEAD_SIZE = _SENSOR_HEAD.size   # 20
COMMAND_HEAD_SIZE = _COMMAND_HEAD.size  # 10
CONFIG_HEAD_SIZE = _CONFIG_HEAD.size   # 11
#: Longest payload + CRC of any frame (a sensor frame of MAX_LEGS legs).
MAX_FRAME_SIZE = SENSOR_HEAD_SIZE + MAX_LEGS * _SENSOR_LEG.size + _CRC.size
#: Longest COBS-encoded frame without its delimiter (one code byte per 254 bytes).
MAX_ENCODED_SIZE = MAX_FRAME_SIZE + MAX_FRAME_SIZE // 254 + 1


class FrameError(ValueError):
    """A received frame is invalid; ``reason`` is one of :data:`ERROR_REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


ERROR_REASONS = ("cobs", "crc", "length", "version", "type")


# --- CRC-16/CCITT-FALSE -----------------------------------------------------

def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_TABLE = _crc_table()


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0).

    Check value: ``crc16_ccitt_false(b"123456789") == 0x29B1``.
    """
    crc = 0xFFFF
    table = _TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFF00) ^ table[(crc >> 8) ^ byte]
    return crc


# --- COBS -------------------------------------------------------------------

def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing of ``data`` (no delimiter appended).

    Canonical form (Cheshire & Baker 1999): a block of 254 non-zero bytes that
    ends the input is not followed by an empty block.
    """
    out = bytearray(b"\x00")
    code_index = 0
    code = 1
    n = len(data)
    for i, byte in enumerate(data):
        if byte:
            out.append(byte)
            code += 1
        if not byte or code == 0xFF:
            out[code_index] = code
            code = 1
            code_index = len(out)
            if not byte or i + 1 < n:
                out.append(0)
    if code_index < len(out):  # else the input ended on a full block: no empty block after it
        out[code_index] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; :class:`FrameError` ('cobs') if malformed."""
    out = bytearray()
    i = 0
    n = len(data)
    if n == 0:
        raise FrameError("cobs", "empty frame")
    while i < n:
        code = data[i]
        if code == 0:
            raise FrameError("cobs", f"zero code byte at {i}")
        end = i + code
        if end > n:
            raise FrameError("cobs", f"block at {i} runs past the end")
        out += data[i + 1:end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


# --- Frames -----------------------------------------------------------------

def _check_range(name: str, value: int, bits: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < (1 << bits):
        raise ValueError(f"{name} must be an integer in 0..{(1 << bits) - 1}, got {value!r}")


def _check_legs(count: int) -> None:
    if not 1 <= count <= MAX_LEGS:
        raise ValueError(f"a frame carries 1..{MAX_LEGS} legs, got {count}")


@dataclass(frozen=True)
class SensorFrame:
    """One sample of every leg (Arduino -> host).

    Attributes
    ----------
    seq : int
        Sample counter since the Arduino's reset (+1 per sample, u32).
    t_us : int
        The Arduino's ``micros()`` at the sample (u32, wraps every 2^32 us = 71.6 min).
    status : int
        ``STATUS_*`` flags.
    safe_mask, watchdog_mask : int
        Bit i: leg i's valve is in its safe state; ... because its watchdog expired.
    rx_errors : int
        Incoming frames the Arduino rejected since reset (u16, wraps).
    cmd_seq : int
        ``seq`` of the last command frame the Arduino applied.
    legs : tuple of (p1, p2, piston, knee) tuples
        Raw ADC counts per leg.
    """

    seq: int
    t_us: int
    status: int
    safe_mask: int
    watchdog_mask: int
    rx_errors: int
    cmd_seq: int
    legs: tuple[tuple[int, int, int, int], ...] = field(default_factory=tuple)

    def payload(self) -> bytes:
        _check_range("seq", self.seq, 32)
        _check_range("t_us", self.t_us, 32)
        for name in ("status", "safe_mask", "watchdog_mask"):
            _check_range(name, getattr(self, name), 8)
        _check_range("rx_errors", self.rx_errors, 16)
        _check_range("cmd_seq", self.cmd_seq, 32)
        _check_legs(len(self.legs))
        out = bytearray(_SENSOR_HEAD.pack(PROTOCOL_VERSION, SENSOR_TYPE, self.seq, self.t_us,
                                          len(self.legs), self.status, self.safe_mask,
                                          self.watchdog_mask, self.rx_errors, self.cmd_seq))
        for leg in self.legs:
            if len(leg) != 4:
                raise ValueError(f"a leg has 4 sensor counts, got {len(leg)}")
            for value in leg:
                _check_range("sensor count", value, 16)
            out += _SENSOR_LEG.pack(*leg)
        return bytes(out)


@dataclass(frozen=True)
class CommandFrame:
    """Valve set-points (host -> Arduino).

    Attributes
    ----------
    seq : int
        Sequence of the sensor frame this command answers (u32; echoed back
        as ``SensorFrame.cmd_seq``).
    heartbeat : int
        Incremented by the host for every command frame (u8). The Arduino
        ignores a frame that repeats the previous heartbeat, so a replayed or
        stuck buffer cannot keep the valve enabled.
    enable_mask : int
        Bit i: leg i enabled. A cleared bit sends leg i to its safe state at once.
    fresh_mask : int
        Bit i: this frame carries a new set-point for leg i (feeds leg i's
        watchdog). A stale leg's set-point is ignored.
    setpoints : tuple of int
        Valve set-point per leg, DAC counts (u16).
    """

    seq: int
    heartbeat: int
    enable_mask: int
    fresh_mask: int
    setpoints: tuple[int, ...] = field(default_factory=tuple)

    def payload(self) -> bytes:
        _check_range("seq", self.seq, 32)
        for name in ("heartbeat", "enable_mask", "fresh_mask"):
            _check_range(name, getattr(self, name), 8)
        _check_legs(len(self.setpoints))
        out = bytearray(_COMMAND_HEAD.pack(PROTOCOL_VERSION, COMMAND_TYPE, self.seq,
                                           self.heartbeat, self.enable_mask, self.fresh_mask,
                                           len(self.setpoints)))
        for value in self.setpoints:
            _check_range("setpoint", value, 16)
            out += struct.pack("<H", value)
        return bytes(out)


@dataclass(frozen=True)
class ConfigFrame:
    """Failsafe configuration (host -> Arduino), sent after every (re)connect.

    Attributes
    ----------
    seq : int
        Host's configuration counter (u32).
    watchdog_ms : int
        A leg without a fresh valid command for longer than this goes safe (u16).
    period_us : int
        Sample period (u16).
    legs : tuple of (safe, min, max) tuples
        Per leg, DAC counts: the safe-state set-point (spool centred) and the
        range every set-point is clamped to.
    """

    seq: int
    watchdog_ms: int
    period_us: int
    legs: tuple[tuple[int, int, int], ...] = field(default_factory=tuple)

    def payload(self) -> bytes:
        _check_range("seq", self.seq, 32)
        _check_range("watchdog_ms", self.watchdog_ms, 16)
        _check_range("period_us", self.period_us, 16)
        _check_legs(len(self.legs))
        out = bytearray(_CONFIG_HEAD.pack(PROTOCOL_VERSION, CONFIG_TYPE, self.seq,
                                          self.watchdog_ms, self.period_us, len(self.legs)))
        for leg in self.legs:
            if len(leg) != 3:
                raise ValueError(f"a leg has (safe, min, max) counts, got {len(leg)} values")
            for value in leg:
                _check_range("DAC count", value, 16)
            out += _CONFIG_LEG.pack(*leg)
        return bytes(out)


@dataclass(frozen=True)
class IdentityFrame:
    """What the firmware is (Arduino -> host): sent at boot and on request.

    Its layout is the same in every protocol version, so a host can name the
    version a firmware speaks even when it speaks another one.

    Attributes
    ----------
    version : int
        The protocol version the firmware speaks (u8).
    board : int
        ``BOARD_*``: the MCU it was built for.
    n_legs : int
        Legs it was built for (u8).
    build_id : int
        Hash of the sketch's sources and build flags (u64, firmware/Makefile):
        the same sources and flags give the same value.
    """

    version: int
    board: int
    n_legs: int
    build_id: int

    def payload(self) -> bytes:
        for name in ("version", "board", "n_legs"):
            _check_range(name, getattr(self, name), 8)
        _check_range("build_id", self.build_id, 64)
        return _IDENTITY.pack(self.version, IDENTITY_TYPE, self.board, self.n_legs, self.build_id)


@dataclass(frozen=True)
class IdentifyFrame:
    """The host's request for an :class:`IdentityFrame` (host -> Arduino); any version."""

    version: int = PROTOCOL_VERSION

    def payload(self) -> bytes:
        _check_range("version", self.version, 8)
        return _IDENTIFY.pack(self.version, IDENTIFY_TYPE)


Frame = Union[SensorFrame, CommandFrame, ConfigFrame, IdentityFrame, IdentifyFrame]


def encode(frame: Frame) -> bytes:
    """Wire bytes of ``frame``: COBS(payload + CRC) followed by the 0x00 delimiter."""
    payload = frame.payload()
    return cobs_encode(payload + _CRC.pack(crc16_ccitt_false(payload))) + DELIMITER


def frame_type(frame: Frame) -> int:
    """The type byte of a frame (SENSOR_TYPE, COMMAND_TYPE or CONFIG_TYPE)."""
    return {SensorFrame: SENSOR_TYPE, CommandFrame: COMMAND_TYPE, ConfigFrame: CONFIG_TYPE,
            IdentityFrame: IDENTITY_TYPE, IdentifyFrame: IDENTIFY_TYPE}[type(frame)]


def frame_legs(frame: Frame) -> int:
    """The number of legs a frame carries."""
    if isinstance(frame, IdentityFrame):
        return frame.n_legs
    if isinstance(frame, IdentifyFrame):
        return 0
    return len(frame.setpoints) if isinstance(frame, CommandFrame) else len(frame.legs)


def wire_size(frame_type: int, n_legs: int) -> int:
    """Bytes on the wire of one frame (COBS overhead and delimiter included)."""
    body = {SENSOR_TYPE: SENSOR_HEAD_SIZE + 8 * n_legs, COMMAND_TYPE: COMMAND_HEAD_SIZE + 2 * n_legs,
            CONFIG_TYPE: CONFIG_HEAD_SIZE + 6 * n_legs, IDENTITY_TYPE: _IDENTITY.size,
            IDENTIFY_TYPE: _IDENTIFY.size}[frame_type] + _CRC.size
    return body + body // 254 + 1 + 1


def decode_frame(encoded: bytes) -> Frame:
    """Decode the bytes between two delimiters into a frame.

    Raises
    ------
    FrameError
        With ``reason`` 'cobs', 'crc', 'length', 'version' or 'type'. A
        frame is only ever returned if its CRC is right.
    """
    raw = cobs_decode(encoded)
    if len(raw) < 2 + _CRC.size:
        raise FrameError("length", f"{len(raw)} bytes is too short for a frame")
    payload, (crc,) = raw[:-2], _CRC.unpack(raw[-2:])
    if crc16_ccitt_false(payload) != crc:
        raise FrameError("crc", f"CRC 0x{crc:04X} does not match the payload")
    version, kind = payload[0], payload[1]
    if kind == IDENTITY_TYPE:  # any version: the layout never changes
        if len(payload) != _IDENTITY.size:
            raise FrameError("length", f"identity frame of {len(payload)} payload bytes, expected "
                                       f"{_IDENTITY.size}")
        _, _, board, n_legs, build_id = _IDENTITY.unpack(payload)
        return IdentityFrame(version, board, n_legs, build_id)
    if kind == IDENTIFY_TYPE:
        if len(payload) != _IDENTIFY.size:
            raise FrameError("length", f"identify frame of {len(payload)} payload bytes, expected "
                                       f"{_IDENTIFY.size}")
        return IdentifyFrame(version)
    if version != PROTOCOL_VERSION:
        raise FrameError("version", f"protocol version {version}, expected {PROTOCOL_VERSION}")
    if kind == SENSOR_TYPE:
        if len(payload) < SENSOR_HEAD_SIZE:
            raise FrameError("length", "sensor frame header truncated")
        (_, _, seq, t_us, n_legs, status, safe_mask, watchdog_mask, rx_errors,
         cmd_seq) = _SENSOR_HEAD.unpack_from(payload)
        _expect_length(payload, SENSOR_HEAD_SIZE + 8 * n_legs, n_legs, "sensor")
        legs = tuple(_SENSOR_LEG.unpack_from(payload, SENSOR_HEAD_SIZE + 8 * i)
                     for i in range(n_legs))
        return SensorFrame(seq, t_us, status, safe_mask, watchdog_mask, rx_errors, cmd_seq, legs)
    if kind == COMMAND_TYPE:
        if len(payload) < COMMAND_HEAD_SIZE:
            raise FrameError("length", "command frame header truncated")
        _, _, seq, heartbeat, enable_mask, fresh_mask, n_legs = _COMMAND_HEAD.unpack_from(payload)
        _expect_length(payload, COMMAND_HEAD_SIZE + 2 * n_legs, n_legs, "command")
        setpoints = struct.unpack_from(f"<{n_legs}H", payload, COMMAND_HEAD_SIZE)
        return CommandFrame(seq, heartbeat, enable_mask, fresh_mask, tuple(setpoints))
    if kind == CONFIG_TYPE:
        if len(payload) < CONFIG_HEAD_SIZE:
            raise FrameError("length", "config frame header truncated")
        _, _, seq, watchdog_ms, period_us, n_legs = _CONFIG_HEAD.unpack_from(payload)
        _expect_length(payload, CONFIG_HEAD_SIZE + 6 * n_legs, n_legs, "config")
        legs = tuple(_CONFIG_LEG.unpack_from(payload, CONFIG_HEAD_SIZE + 6 * i)
                     for i in range(n_legs))
        return ConfigFrame(seq, watchdog_ms, period_us, legs)
    raise FrameError("type", f"unknown frame type 0x{kind:02X}")


def _expect_length(payload: bytes, expected: int, n_legs: int, what: str) -> None:
    if not 1 <= n_legs <= MAX_LEGS:
        raise FrameError("length", f"{what} frame with {n_legs} legs")
    if len(payload) != expected:
        raise FrameError("length", f"{what} frame of {n_legs} legs has {len(payload)} payload "
                                   f"bytes, expected {expected}")


class FrameDecoder:
    """Incremental decoder of a byte stream: bytes in, valid frames out.

    Splits the stream at 0x00 delimiters and decodes each piece; invalid
    pieces are counted by reason in :attr:`errors` and skipped, so the decoder
    is back in sync at the next delimiter. A piece longer than any valid
    frame is discarded as soon as it is too long (``errors['length']``), so
    a stream without delimiters cannot grow the buffer.

    When ``skip_partial`` is true, an invalid first piece after :meth:`reset`
    (or construction) is dropped without counting it as an error: a receiver
    that starts listening mid-stream sees the tail of a frame first.
    """

    def __init__(self, skip_partial: bool = True) -> None:
        self.errors = {reason: 0 for reason in ERROR_REASONS}
        self.frames = 0
        self.bytes_discarded = 0
        self._skip_partial = skip_partial
        self.reset()

    def reset(self) -> None:
        """Forget buffered bytes (after reopening the port)."""
        self._buffer = bytearray()
        self._skipping = self._skip_partial
        self._overlong = False

    def feed(self, data: bytes) -> list[Frame]:
        """Decode every complete frame in ``data`` (plus what was buffered)."""
        frames: list[Frame] = []
        pieces = bytes(data).split(DELIMITER)
        # All pieces but the last end at a delimiter.
        for index, piece in enumerate(pieces):
            last = index == len(pieces) - 1
            if self._overlong:
                self.bytes_discarded += len(piece)
                if not last:
                    self._overlong = False
                continue
            if len(self._buffer) + len(piece) > MAX_ENCODED_SIZE:
                self.bytes_discarded += len(self._buffer) + len(piece)
                self._buffer.clear()
                if not self._skipping:
                    self.errors["length"] += 1
                self._skipping = False
                self._overlong = last
                continue
            self._buffer += piece
            if last:
                break
            chunk = bytes(self._buffer)
            self._buffer.clear()
            if not chunk:  # two delimiters in a row (e.g. a sender's leading flush byte)
                self._skipping = False
                continue
            partial, self._skipping = self._skipping, False
            try:
                frames.append(decode_frame(chunk))
                self.frames += 1
            except FrameError as exc:
                if not partial:
                    self.errors[exc.reason] += 1
                self.bytes_discarded += len(chunk)
        return frames


# --- Text form (test vectors, logs) ----------------------------------------
# One line per frame, as firmware/test/host_test.cpp prints and parses it:
#   sensor seq=1 t_us=2 status=1 safe=0 watchdog=0 rx_errors=0 cmd_seq=0 legs=1:2:3:4,5:6:7:8
#   command seq=5 heartbeat=7 enable=3 fresh=1 setpoints=2048,100
#   config seq=1 watchdog_ms=50 period_us=1000 legs=2048:0:4095
#   identity version=1 board=1 n_legs=1 build=0123456789abcdef
#   identify version=1

def to_text(frame: Frame) -> str:
    """The one-line text form of a frame."""
    if isinstance(frame, SensorFrame):
        legs = ",".join(":".join(str(v) for v in leg) for leg in frame.legs)
        return (f"sensor seq={frame.seq} t_us={frame.t_us} status={frame.status} "
                f"safe={frame.safe_mask} watchdog={frame.watchdog_mask} "
                f"rx_errors={frame.rx_errors} cmd_seq={frame.cmd_seq} legs={legs}")
    if isinstance(frame, CommandFrame):
        return (f"command seq={frame.seq} heartbeat={frame.heartbeat} enable={frame.enable_mask} "
                f"fresh={frame.fresh_mask} setpoints={','.join(str(v) for v in frame.setpoints)}")
    if isinstance(frame, ConfigFrame):
        legs = ",".join(":".join(str(v) for v in leg) for leg in frame.legs)
        return (f"config seq={frame.seq} watchdog_ms={frame.watchdog_ms} "
                f"period_us={frame.period_us} legs={legs}")
    if isinstance(frame, IdentityFrame):
        return (f"identity version={frame.version} board={frame.board} n_legs={frame.n_legs} "
                f"build={frame.build_id:016x}")
    if isinstance(frame, IdentifyFrame):
        return f"identify version={frame.version}"
    raise TypeError(f"not a frame: {frame!r}")


def from_text(line: str) -> Frame:
    """Inverse of :func:`to_text`; ValueError if the line is not a frame."""
    kind, *tokens = line.split()
    values = dict(token.split("=", 1) for token in tokens)

    def legs(text: str, width: int) -> tuple:
        out = tuple(tuple(int(v, 0) for v in leg.split(":")) for leg in text.split(","))
        if any(len(leg) != width for leg in out):
            raise ValueError(f"legs of {width} values expected: {text!r}")
        return out

    n = {k: int(v, 0) for k, v in values.items() if k not in ("legs", "setpoints", "build")}
    if kind == "sensor":
        return SensorFrame(n["seq"], n["t_us"], n["status"], n["safe"], n["watchdog"],
                           n["rx_errors"], n["cmd_seq"], legs(values["legs"], 4))
    if kind == "command":
        return CommandFrame(n["seq"], n["heartbeat"], n["enable"], n["fresh"],
                            tuple(int(v, 0) for v in values["setpoints"].split(",")))
    if kind == "config":
        return ConfigFrame(n["seq"], n["watchdog_ms"], n["period_us"], legs(values["legs"], 3))
    if kind == "identity":
        if len(values["build"]) != 16:
            raise ValueError(f"build must be 16 hex digits: {values['build']!r}")
        return IdentityFrame(n["version"], n["board"], n["n_legs"], int(values["build"], 16))
    if kind == "identify":
        return IdentifyFrame(n["version"])
    raise ValueError(f"not a frame line: {line!r}")
