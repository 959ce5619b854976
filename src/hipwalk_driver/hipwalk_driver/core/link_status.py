"""The serial link's observable state: its states, its counters, a snapshot (no ROS).

:class:`~hipwalk_driver.core.link.SerialLink` keeps a :class:`LinkState` and
:class:`LinkCounters` and hands out a consistent :class:`LinkSnapshot` of
them; :func:`hipwalk_driver.core.link_diagnosis.diagnose` reads the snapshots.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

from hipwalk_driver.core import codec


class LinkState(str, enum.Enum):
    DISCONNECTED = "disconnected"  # port not open; retrying with backoff
    IDENTIFYING = "identifying"    # port open, waiting for the firmware's identity frame
    REFUSED = "refused"            # the firmware's identity refused (or none came): nothing sent
    WAITING = "waiting"            # port open, identity taken, no valid frame yet
    STREAMING = "streaming"        # valid frames arriving
    STALLED = "stalled"            # port open, no valid frame for stall_timeout_ms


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
