"""SerialLink against the emulator over a real pseudo-terminal (no ROS).

One emulator (two legs, in this process) and one link serve the tests in
order; each test starts from a clean, streaming link. Realtime: the checks
are robust properties (counters move, states are reached); the one timing
that is asserted is the failsafe's bound, on the emulator's own clock
(exact) and on the wall clock (with a stated margin).

The rules for each received frame (sequence numbers, restarts, duplicates,
ADC range) are tested below on frames built with the codec, fed to a link
on a scripted port, step by step on a clock of the test's own (``Stream``).
"""
from __future__ import annotations

import dataclasses
import math
import os
import threading
import time

import pytest
import serial

from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR, DRIVER_FILE
from hipwalk_driver.core import codec
from hipwalk_driver.core.calibration import load_driver_config
from hipwalk_driver.core.emulator import ArduinoEmulator
from hipwalk_driver.core import serial_io
from hipwalk_driver.core.link import CONFIG_RETRY_S, SerialLink
from hipwalk_driver.core.link_clock import ArduinoClock
from hipwalk_driver.core.link_diagnosis import ERROR, OK, WARN, diagnose
from hipwalk_driver.core.link_status import LinkState
from hipwalk_driver.core.stream_sequence import RESYNC_FRAMES

CENTRE_A = 0.012


def wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.005)


class Rig:
    def __init__(self, tmp_path, start_us: int = 0) -> None:
        self.config = load_config(CONFIG_DIR)
        driver = load_driver_config(DRIVER_FILE)
        self.emulator = ArduinoEmulator(self.config, driver, n_legs=2,
                                        link=tmp_path / "arduino", start_us=start_us)
        self.samples = []
        self.logs = []
        self._lock = threading.Lock()
        port = self.emulator.start()
        self.driver = dataclasses.replace(driver, port=port, stall_timeout_ms=100.0,
                                          reconnect_initial_s=0.05, reconnect_max_s=0.4)
        self.link = SerialLink(self.driver, 2, self.emulator.period_us, [CENTRE_A, CENTRE_A],
                               self._sample, log=lambda level, msg: self.logs.append((level, msg)))
        self.link.start()

    def _sample(self, sample) -> None:
        with self._lock:
            self.samples.append(sample)

    def recent(self, n: int = 1):
        with self._lock:
            return list(self.samples[-n:])

    def count(self) -> int:
        with self._lock:
            return len(self.samples)

    def streaming(self, frames: int = 50) -> None:
        self.emulator.faults.clear()
        start = self.count()
        wait_for(lambda: self.link.state == LinkState.STREAMING and self.count() >= start + frames,
                 10.0, "the link streaming")

    def close(self) -> None:
        self.link.stop()
        self.emulator.stop()


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    rig = Rig(tmp_path_factory.mktemp("link"))
    try:
        rig.streaming()
        yield rig
    finally:
        rig.close()


def test_samples_are_the_plants_sensor_readings_converted_to_si(rig):
    from hipwalk_sim.core.simulated_leg import SimulatedLeg

    rig.streaming(300)
    samples = rig.recent(200)
    config = rig.config
    # Replay the emulator's plant (same seeds, valve centred, nothing commanded).
    references = [SimulatedLeg(config, config.sim.seed + i) for i in range(2)]
    readings = {}
    last = samples[-1].frame.seq
    for k in range(last + 1):
        for i, plant in enumerate(references):
            piston_m, theta2_rad, p1_pa, p2_pa = plant.sample()
            if k >= samples[0].frame.seq:
                readings[(k, i)] = (p1_pa, p2_pa, piston_m, theta2_rad)
            plant.advance(None)
    for sample in samples:
        for i in range(2):
            assert sample.legs[i] == pytest.approx(readings[(sample.frame.seq, i)], rel=1e-9,
                                                   abs=1e-12)
    # Sequence +1 per frame, stamps exactly one period apart (the Arduino's clock).
    sequences = [s.sequence for s in samples]
    assert sequences == list(range(sequences[0], sequences[0] + len(samples)))
    steps = {b.stamp_ns - a.stamp_ns for a, b in zip(samples, samples[1:])}
    assert steps == {rig.emulator.period_us * 1000}


def test_a_command_reaches_the_valve_and_the_watchdog_makes_it_safe_within_the_bound(rig):
    rig.streaming()
    valve = rig.driver.calibration[0].valve
    events_before = len(rig.emulator.events)
    for _ in range(100):  # 0.1 s of commands to leg 0 only
        assert rig.link.command(0, 0.014, True, rig.recent()[0].sequence) == ""
        time.sleep(0.001)
    wait_for(lambda: rig.emulator.supervisor.outputs[0] == valve.to_counts(0.014, 12), 2.0,
             "the set-point applied")
    assert rig.emulator.supervisor.safe_mask == 2  # leg 1 never commanded: still safe

    def trips_after_the_last_command() -> list:
        # A loaded moment can leave more than the watchdog between two of the commands
        # above (a trip, then active again): the trip that counts follows the last one.
        events = [e for e in rig.emulator.events[events_before:] if e.leg == 0]
        last = max((i for i, e in enumerate(events) if e.event == "active"), default=-1)
        return [e for e in events[last + 1:] if e.event == "safe" and e.reason == "watchdog"]

    wait_for(trips_after_the_last_command, 2.0, "the watchdog")
    event = trips_after_the_last_command()[0]
    period_ms = rig.emulator.period_us / 1000
    watchdog_ms = rig.driver.watchdog_ms
    # On the emulator's (the Arduino's) clock: more than the watchdog, at most one period
    # more. (The wall-clock figure is asserted in tests/realtime/test_hil_realtime.py, where
    # the emulator is a process of its own; here it shares the interpreter with the link and
    # pytest.)
    assert watchdog_ms < event.elapsed_ms <= watchdog_ms + period_ms
    assert rig.emulator.supervisor.outputs[0] == valve.to_counts(CENTRE_A, 12)
    # The link saw the trip in the frames.
    wait_for(lambda: rig.recent()[0].frame.watchdog_mask & 1, 1.0, "the watchdog bit")
    assert rig.link.counters.watchdog_trips >= 1


def test_non_finite_commands_are_never_sent_and_out_of_range_ones_are_clamped(rig):
    rig.streaming()
    sequence = rig.recent()[0].sequence
    for _ in range(5):
        rig.link.command(1, 0.015, True, sequence)
        time.sleep(0.002)
    wait_for(lambda: not rig.emulator.supervisor.safe_mask & 2, 2.0, "leg 1 commanded")
    before = rig.link.counters.commands_invalid
    assert rig.link.command(1, math.nan, True, sequence) == "non-finite"
    wait_for(lambda: rig.emulator.supervisor.safe_mask & 2, 1.0, "leg 1 safe at once")
    event = rig.emulator.events[-1]
    assert (event.event, event.leg, event.reason) == ("safe", 1, "disabled")  # at once
    assert rig.link.counters.commands_invalid == before + 1
    assert rig.link.command(1, math.inf, True, sequence) == "non-finite"
    assert rig.link.command(1, 5.0, True, sequence) == "clamped"
    wait_for(lambda: rig.emulator.supervisor.outputs[1] == rig.driver.dac_range(1)[1], 1.0,
             "the clamped set-point")
    rig.link.disable()
    wait_for(lambda: rig.emulator.supervisor.safe_mask == 3, 1.0, "every leg safe")


def test_corrupted_bytes_are_counted_and_the_stream_goes_on(rig):
    rig.streaming()
    before = dataclasses.replace(rig.link.counters)
    snapshot = rig.link.snapshot()
    rig.emulator.faults.set_faults(corrupt=0.2)
    start = rig.count()
    wait_for(lambda: rig.link.counters.crc_failures > before.crc_failures + 10
             and rig.count() > start + 300, 10.0, "corrupted frames")
    rig.emulator.faults.clear()
    now = rig.link.counters
    assert now.framing_errors > before.framing_errors
    assert now.sequence_gaps > before.sequence_gaps  # each damaged frame is a lost one
    reports = diagnose(rig.link.snapshot(), snapshot, rig.driver, ["left", "right"], True)
    assert reports[0].level == WARN and "CRC failure" in reports[0].message
    rig.streaming(100)  # still streaming, nothing to reconnect
    assert rig.link.counters.disconnects == before.disconnects


def test_dropped_frames_are_counted_as_sequence_gaps(rig):
    rig.streaming()
    before = dataclasses.replace(rig.link.counters)
    dropped = rig.emulator.counters.frames_dropped
    rig.emulator.faults.set_faults(drop=0.1)
    wait_for(lambda: rig.link.counters.frames_lost > before.frames_lost + 20, 10.0, "lost frames")
    rig.emulator.faults.clear()
    rig.streaming()
    now = rig.link.counters
    # Every dropped frame is a lost one, and a drop is not a corruption.
    assert now.frames_lost - before.frames_lost == rig.emulator.counters.frames_dropped - dropped
    assert now.sequence_gaps > before.sequence_gaps
    assert (now.crc_failures, now.framing_errors) == (before.crc_failures, before.framing_errors)


def test_a_stalled_stream_is_an_error_and_streaming_resumes(rig):
    rig.streaming()
    before = rig.link.snapshot()
    rig.emulator.faults.stall(0.5)
    wait_for(lambda: rig.link.state == LinkState.STALLED, 2.0, "the stall detected")
    reports = diagnose(rig.link.snapshot(), before, rig.driver, ["left", "right"], True)
    assert reports[0].level == ERROR and "stalled" in reports[0].message
    assert {r.level for r in reports[1:]} == {ERROR}  # valve state unknown while stalled
    wait_for(lambda: rig.link.state == LinkState.STREAMING, 3.0, "the stream back")
    assert rig.link.counters.stalls == before.counters.stalls + 1
    assert rig.link.counters.disconnects == before.counters.disconnects


@pytest.mark.parametrize("reset", [False, True])
def test_an_unplugged_port_is_an_error_then_the_link_reconnects_and_streams(rig, reset):
    rig.streaming()
    before = rig.link.snapshot()
    last = rig.recent()[0]
    rig.emulator.faults.unplug(0.6, reset=reset)
    wait_for(lambda: rig.link.state == LinkState.DISCONNECTED, 2.0, "the loss detected")
    reports = diagnose(rig.link.snapshot(), before, rig.driver, ["left", "right"], True)
    assert reports[0].level == ERROR and "not open" in reports[0].message
    wait_for(lambda: rig.link.counters.open_failures > before.counters.open_failures, 2.0,
             "a failed reopen (port absent)")
    rig.streaming(100)
    now = rig.link.counters
    assert now.disconnects == before.counters.disconnects + 1
    assert now.reconnects == before.counters.reconnects + 1
    assert now.arduino_resets == before.counters.arduino_resets + (1 if reset else 0)
    after = rig.recent(100)
    # Published sequence and stamps keep increasing across the outage (and the reset).
    assert after[0].sequence > last.sequence and after[0].stamp_ns > last.stamp_ns
    assert [s.sequence for s in after] == list(range(after[0].sequence, after[0].sequence + 100))
    assert after[-1].frame.status & codec.STATUS_CONFIGURED  # configured again
    assert any("lost" in message for level, message in rig.logs if level == "error")
    reports = diagnose(rig.link.snapshot(), rig.link.snapshot(), rig.driver, ["left", "right"],
                       True)
    assert reports[0].level == OK, reports[0].message


def test_stamps_cross_the_32_bit_microsecond_wrap(tmp_path):
    rig = Rig(tmp_path, start_us=(1 << 32) - 300_000)  # wraps 0.3 s after the start
    try:
        rig.streaming(600)
        samples = rig.recent(600)
        assert samples[0].frame.t_us > samples[-1].frame.t_us  # the raw clock wrapped
        # Each stamp step is the Arduino's clock step, modulo 2^32 us: one period per
        # frame, or more where the emulator (a thread of this loaded process) was held
        # for over a second and resynchronised (its clock ran on; seen under load).
        steps = [(b.stamp_ns - a.stamp_ns, ((b.frame.t_us - a.frame.t_us) & 0xFFFFFFFF) * 1000)
                 for a, b in zip(samples, samples[1:])]
        assert all(stamp_step == clock_step for stamp_step, clock_step in steps), steps
        assert min(step for step, _ in steps) == 1_000_000
    finally:
        rig.close()


def test_arduino_clock_unwraps_and_keeps_the_first_offset():
    clock = ArduinoClock()
    base_ns = 5_000_000_000
    t0 = (1 << 32) - 1500
    assert clock.stamp(t0, base_ns) == base_ns
    assert clock.stamp((t0 + 1000) & 0xFFFFFFFF, base_ns + 3_000_000) == base_ns + 1_000_000
    # The third frame arrives 0.1 ms "early": the first one had been delayed by at least that.
    assert clock.stamp((t0 + 2000) & 0xFFFFFFFF, base_ns + 1_900_000) == base_ns + 2_000_000
    assert clock.min_delay_ns == -100_000
    # The second frame came 2.1 ms later than the least delay seen.
    assert clock.lateness_ns(base_ns + 1_000_000, base_ns + 3_000_000) == 2_100_000
    clock.reset()
    assert clock.stamp(7, base_ns, not_before_ns=base_ns + 10_000_000) == base_ns + 10_000_000


class _PipePort:
    """The two attributes of a pyserial port that the link's writer uses, on a pipe."""

    def __init__(self, write_timeout: float) -> None:
        self.read_fd, self.fd = os.pipe()
        os.set_blocking(self.fd, False)  # as pyserial opens a port
        self.write_timeout = write_timeout

    def close(self) -> None:
        os.close(self.read_fd)
        os.close(self.fd)


def test_a_frame_written_whole_is_sent_even_if_the_writer_was_late(monkeypatch):
    # pyserial 3.5's write raises its timeout when the deadline passed during a write
    # that took every byte; a descheduled thread then reported a sent frame as unsent.
    port = _PipePort(write_timeout=0.01)
    real_write = os.write

    def late_write(fd, data):
        written = real_write(fd, data)
        time.sleep(0.03)  # the thread descheduled right after the write
        return written

    monkeypatch.setattr("hipwalk_driver.core.serial_io.os.write", late_write)
    try:
        serial_io.write_all(port, b"\x01\x02\x03\x00")
        assert os.read(port.read_fd, 16) == b"\x01\x02\x03\x00"
    finally:
        port.close()


def test_a_port_without_room_is_a_write_timeout():
    port = _PipePort(write_timeout=0.02)
    try:
        while True:  # fill the pipe: nobody reads it
            try:
                os.write(port.fd, b"\x00" * 4096)
            except BlockingIOError:
                break
        with pytest.raises(serial.SerialTimeoutException):
            serial_io.write_all(port, b"\x01" * 64)
    finally:
        port.close()


# --- The received stream, frame by frame (no emulator, no thread) -----------------------

GOOD_COUNTS = (512, 512, 512, 512)


def sensor_frame(seq: int, configured: bool = True, t_us: int | None = None,
                 legs: tuple = (GOOD_COUNTS,)) -> codec.SensorFrame:
    """A frame as the Arduino sends it: ``t_us`` one period per sample from its reset."""
    return codec.SensorFrame(seq=seq & 0xFFFFFFFF,
                             t_us=(seq * 1000 if t_us is None else t_us) & 0xFFFFFFFF,
                             status=codec.STATUS_CONFIGURED if configured else 0, safe_mask=1,
                             watchdog_mask=0, rx_errors=0, cmd_seq=0, legs=legs)


class ScriptedPort:
    """The part of a pyserial port the link uses: each read returns the next scripted chunk."""

    timeout = 0.0
    in_waiting = 0

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.sent = bytearray()
        self.unplugged = False

    def reset_input_buffer(self) -> None:
        self.chunks.clear()

    def read(self, size: int) -> bytes:
        if self.unplugged:
            raise serial.SerialException("device disconnected")
        return self.chunks.pop(0) if self.chunks else b""

    def write(self, data: bytes) -> int:
        self.sent += data
        return len(data)

    def close(self) -> None:
        pass


class Stream:
    """A SerialLink driven step by step on a scripted port and a clock of its own.

    Each frame fed is one reader step 1 ms after the previous one (the link's
    monotonic clock and ROS time both), so the log throttling and the
    configuration retries are judged on this clock, never on the machine's.
    """

    def __init__(self, n_legs: int = 1) -> None:
        self.t_s = 1000.0
        self.driver = dataclasses.replace(load_driver_config(DRIVER_FILE), port="/dev/scripted",
                                          stall_timeout_ms=60_000.0)
        self.ports: list[ScriptedPort] = []
        self.samples = []
        self.logs: list[tuple[str, str]] = []
        self.link = SerialLink(self.driver, n_legs, 1000, [CENTRE_A] * n_legs, self.samples.append,
                               now_ns=lambda: round(self.t_s * 1e9),
                               log=lambda level, message: self.logs.append((level, message)),
                               serial_factory=self._open, monotonic=lambda: self.t_s)
        self.link._step()  # opens the port and asks the firmware's identity
        assert self.link.state == LinkState.IDENTIFYING and self.configs_sent() == 0
        self.identify()  # the identity taken: the configuration is sent
        assert self.link.state == LinkState.WAITING and self.configs_sent() == 1

    def identify(self, frame: codec.IdentityFrame | None = None) -> None:
        """The firmware answers the link's identity request (one reader step)."""
        frame = frame or codec.IdentityFrame(codec.PROTOCOL_VERSION, codec.BOARD_OTHER,
                                             self.link.n_legs, 0)
        self.ports[-1].chunks.append(codec.encode(frame))
        self.link._step()

    def _open(self, port: str, baud: int) -> ScriptedPort:
        self.ports.append(ScriptedPort())
        return self.ports[-1]

    def feed(self, *frames: codec.SensorFrame) -> None:
        for frame in frames:
            self.t_s += 0.001
            self.ports[-1].chunks.append(codec.encode(frame))
            self.link._step()

    def wait(self, seconds: float) -> None:
        self.t_s += seconds

    def unplug_and_reopen(self) -> None:
        """The port fails on the next read; it is opened again after the backoff."""
        self.ports[-1].unplugged = True
        self.link._step()
        assert self.link.state == LinkState.DISCONNECTED
        self.wait(self.driver.reconnect_max_s)
        self.link._step()
        assert self.link.state == LinkState.IDENTIFYING and len(self.ports) >= 2
        self.identify()
        assert self.link.state == LinkState.WAITING

    def sent(self) -> list:
        frames = []
        for port in self.ports:
            frames += codec.FrameDecoder(skip_partial=False).feed(bytes(port.sent))
        return frames

    def configs_sent(self) -> int:
        return sum(isinstance(f, codec.ConfigFrame) for f in self.sent())

    def sequences(self) -> list[int]:
        return [s.sequence for s in self.samples]

    def lines(self, level: str, text: str) -> list[str]:
        return [m for lv, m in self.logs if lv == level and text in m]


def test_a_frame_with_an_adc_count_outside_the_range_is_counted_and_never_a_sample():
    stream = Stream()
    top = (1 << stream.driver.adc_bits) - 1  # 1023
    before = stream.link.snapshot()
    stream.feed(*(sensor_frame(k) for k in range(5)))
    stream.feed(sensor_frame(5, legs=((65535, 512, 512, 512),)),
                sensor_frame(6, legs=((512, 512, 512, top + 1),)),
                sensor_frame(7, legs=((top, top, top, top),)),  # the top of the range is valid
                sensor_frame(8))
    assert stream.sequences() == [0, 1, 2, 3, 4, 7, 8]
    calibration = stream.driver.calibration[0]
    highest = calibration.to_si((top, top, top, top))
    assert all(value <= limit for s in stream.samples for value, limit in zip(s.legs[0], highest))
    c = stream.link.counters
    assert (c.adc_out_of_range, c.frames) == (2, 7)
    # The refused frames' headers count: no sequence gap, the link streams.
    assert (c.sequence_gaps, c.frames_lost, c.arduino_resets) == (0, 0, 0)
    assert stream.link.state == LinkState.STREAMING
    refused = stream.lines("error", "refused, not published")
    assert len(refused) == 1 and "leg 0 chamber_1_pressure count 65535 outside the 10-bit ADC " \
                                 "range 0..1023" in refused[0], stream.logs
    reports = diagnose(stream.link.snapshot(), before, stream.driver, [""], True)
    values = dict(reports[0].values)
    assert reports[0].level == WARN, reports[0].message
    assert "2 frame(s) refused, ADC count out of range (leg 0 knee_angle count 1024" \
           in reports[0].message, reports[0].message
    assert (values["adc_out_of_range"], values["window_adc_out_of_range"]) == ("2", "2")
    # Nothing but refused frames in a window: no sensor data flows, ERROR.
    before = stream.link.snapshot()
    stream.wait(2.0)
    stream.feed(*(sensor_frame(k, legs=((512, 512, 4095, 512),)) for k in range(9, 20)))
    assert stream.sequences()[-1] == 8
    reports = diagnose(stream.link.snapshot(), before, stream.driver, [""], True)
    assert reports[0].level == ERROR and "no sample published: 11 frame(s) refused" \
        in reports[0].message, reports[0].message
    # One line per LOG_THROTTLE_S, saying how many were not logged.
    refused = stream.lines("error", "refused, not published")
    assert len(refused) == 2 and "(1 more since the last such line)" in refused[1], refused
    stream.feed(sensor_frame(20))
    assert stream.sequences()[-1] == 20 and stream.link.counters.sequence_gaps == 0


def test_repeated_frames_are_dropped_and_counted_without_a_restart_or_a_configuration():
    stream = Stream()
    stream.feed(*(sensor_frame(k) for k in range(10, 15)))
    before = stream.link.snapshot()
    stream.feed(*(sensor_frame(14) for _ in range(226)))
    stream.feed(sensor_frame(15))
    assert stream.sequences() == list(range(10, 16))
    c = stream.link.counters
    assert (c.duplicate_frames, c.arduino_resets, c.sequence_gaps, c.frames) == (226, 0, 0, 6)
    assert stream.configs_sent() == 1  # the one at the opening
    assert not stream.lines("warn", "restarted")
    dropped = stream.lines("warn", "duplicate")
    assert dropped == ["dropped a duplicate sensor frame (sequence 14 and t_us again)"]
    reports = diagnose(stream.link.snapshot(), before, stream.driver, [""], True)
    assert reports[0].level == WARN and "226 duplicate and 0 stale frame(s) dropped" \
        in reports[0].message, reports[0].message
    assert dict(reports[0].values)["window_duplicate_frames"] == "226"
    # A duplicate of an unconfigured frame is no restart either.
    stream.wait(2.0)
    stream.feed(sensor_frame(16, configured=False), sensor_frame(16, configured=False))
    assert stream.sequences()[-1] == 16 and stream.link.counters.arduino_resets == 0
    assert stream.lines("warn", "duplicate")[-1].endswith("(225 more since the last such line)")


def test_a_sequence_going_back_while_configured_is_stale_not_a_restart():
    stream = Stream()
    stream.feed(*(sensor_frame(k) for k in range(4000, 4005)))
    # Back, and far "forward" in raw numbers (4294967283 - 4004 is 4013 back modulo 2^32).
    stream.feed(sensor_frame(500), sensor_frame(0), sensor_frame(4004, t_us=7),
                sensor_frame((1 << 32) - 13))
    stream.feed(sensor_frame(4005), sensor_frame(4007))
    assert stream.sequences() == [4000, 4001, 4002, 4003, 4004, 4005, 4007]
    c = stream.link.counters
    assert (c.stale_frames, c.arduino_resets, c.sequence_gaps, c.frames_lost) == (4, 0, 1, 1)
    assert stream.configs_sent() == 1
    assert len(stream.lines("warn", "stale")) == 1 and not stream.lines("warn", "restarted")


def test_a_restart_is_the_arduinos_signal_configured_cleared_and_the_sequence_goes_on():
    stream = Stream()
    stream.feed(*(sensor_frame(k) for k in range(100, 105)))
    stream.wait(1.0)  # long after the configuration of the opening
    last_stamp = stream.samples[-1].stamp_ns
    before = stream.link.snapshot()
    # The Arduino resets: seq and t_us from 0, not configured until the driver's
    # configuration arrives (two frames later).
    stream.feed(sensor_frame(0, configured=False), sensor_frame(1, configured=False),
                sensor_frame(2), sensor_frame(3))
    assert stream.sequences() == list(range(100, 109))
    assert stream.samples[5].stamp_ns > last_stamp  # stamps re-anchored, still increasing
    assert stream.samples[8].stamp_ns - stream.samples[5].stamp_ns == 3_000_000
    c = stream.link.counters
    assert (c.arduino_resets, c.sequence_gaps, c.stale_frames, c.duplicate_frames) == (1, 0, 0, 0)
    # One configuration for the restart (the second unconfigured frame came within
    # CONFIG_RETRY_S of it).
    assert stream.configs_sent() == 2
    restarted = stream.lines("warn", "restarted")
    assert restarted == ["the Arduino restarted (sequence 104 -> 0, not configured: configuring "
                         "it): stamps re-anchored, the published sequence goes on"]
    report = diagnose(stream.link.snapshot(), before, stream.driver, [""], True)[0]
    assert report.level == WARN and report.message == "the Arduino restarted 1 time(s)", \
        report.message
    # Commands answer the published sequence with the Arduino's own.
    assert stream.link.command(0, CENTRE_A, True, 107) == ""
    assert [f.seq for f in stream.sent() if isinstance(f, codec.CommandFrame)] == [2]
    # Unconfigured frames after unconfigured ones: a gap forward is frames lost, going
    # back is another restart (the Arduino reset before it was configured).
    fresh = Stream()
    fresh.feed(sensor_frame(0, configured=False), sensor_frame(1, configured=False),
               sensor_frame(5, configured=False))
    assert (fresh.link.counters.arduino_resets, fresh.link.counters.frames_lost) == (0, 3)
    fresh.feed(sensor_frame(0, configured=False))
    assert fresh.sequences() == [0, 1, 5, 6] and fresh.link.counters.arduino_resets == 1


def test_the_published_sequence_wraps_modulo_2_32_and_gaps_are_counted_across_the_wrap():
    stream = Stream()
    top = (1 << 32) - 1
    stream.feed(sensor_frame(top - 2), sensor_frame(top - 1), sensor_frame(top), sensor_frame(0),
                sensor_frame(1), sensor_frame(4))
    assert stream.sequences() == [top - 2, top - 1, top, 0, 1, 4]
    c = stream.link.counters
    assert (c.sequence_gaps, c.frames_lost, c.arduino_resets, c.stale_frames) == (1, 2, 0, 0)
    steps = {b.stamp_ns - a.stamp_ns for a, b in zip(stream.samples, stream.samples[1:])}
    assert steps == {1_000_000, 3_000_000}
    # A restart right at the top of the published sequence: it goes on at 0.
    near = Stream()
    near.feed(sensor_frame(top - 1), sensor_frame(top))
    near.feed(sensor_frame(5, configured=False), sensor_frame(6, configured=False))
    assert near.sequences() == [top - 1, top, 0, 1] and near.link.counters.arduino_resets == 1


@pytest.mark.parametrize("case", ["reset, configured before its first frame",
                                  "reset, unconfigured, counted past the old sequence",
                                  "no reset"])
def test_the_first_frame_after_reopening_the_port(case):
    stream = Stream()
    stream.feed(*(sensor_frame(k) for k in range(100, 105)))
    stream.unplug_and_reopen()
    first = {"reset, configured before its first frame": sensor_frame(7),
             "reset, unconfigured, counted past the old sequence":
                 sensor_frame(400, configured=False),
             "no reset": sensor_frame(300)}[case]
    stream.feed(first, sensor_frame(first.seq + 1))
    restarted = case != "no reset"
    c = stream.link.counters
    assert c.arduino_resets == (1 if restarted else 0)
    assert (c.stale_frames, c.sequence_gaps) == (0, 0)  # the outage's frames are not "lost"
    assert stream.sequences()[5:] == ([105, 106] if restarted else [300, 301])
    assert len(stream.lines("warn", "restarted")) == (1 if restarted else 0)


def test_a_restart_whose_unconfigured_frames_were_all_lost_is_followed_after_resync_frames():
    stream = Stream()
    stream.feed(*(sensor_frame(k) for k in range(5000, 5005)))
    # Configured again (e.g. a changed configuration sent while it restarted) before any
    # of its unconfigured frames got through: configured frames counting up from 0.
    stream.feed(*(sensor_frame(k) for k in range(RESYNC_FRAMES + 2)))
    c = stream.link.counters
    assert (c.stale_frames, c.arduino_resets) == (RESYNC_FRAMES - 1, 1)
    assert stream.sequences() == list(range(5000, 5008))
    assert stream.samples[5].frame.seq == RESYNC_FRAMES - 1


def test_an_arduino_alternating_restarts_gets_throttled_lines_and_configurations():
    stream = Stream()
    stream.feed(sensor_frame(1))
    stream.wait(1.0)
    for _ in range(250):  # 0.5 s: reset, configured, reset, ...
        stream.feed(sensor_frame(0, configured=False), sensor_frame(1))
    c = stream.link.counters
    assert (c.arduino_resets, c.sequence_gaps, c.duplicate_frames) == (250, 0, 0)
    assert len(stream.lines("warn", "restarted")) == 1
    # Configurations at most every CONFIG_RETRY_S: 0.5 s / 0.05 s, and the opening's.
    assert stream.configs_sent() <= 1 + math.ceil(0.5 / CONFIG_RETRY_S) + 1
    sequences = stream.sequences()
    assert sequences == list(range(sequences[0], sequences[0] + len(sequences)))


# --- The firmware's identity -------------------------------------------------------------

class Unidentified(Stream):
    """A Stream whose port is open and whose firmware has not answered yet."""

    def __init__(self, firmware_build_id: str = "", identity_timeout_ms: float = 3000.0) -> None:
        self.t_s = 1000.0
        self.driver = dataclasses.replace(load_driver_config(DRIVER_FILE), port="/dev/scripted",
                                          stall_timeout_ms=60_000.0,
                                          firmware_build_id=firmware_build_id,
                                          identity_timeout_ms=identity_timeout_ms)
        self.ports = []
        self.samples = []
        self.logs = []
        self.link = SerialLink(self.driver, 1, 1000, [CENTRE_A], self.samples.append,
                               now_ns=lambda: round(self.t_s * 1e9),
                               log=lambda level, message: self.logs.append((level, message)),
                               serial_factory=self._open, monotonic=lambda: self.t_s)
        self.link._step()
        assert self.link.state == LinkState.IDENTIFYING

    def requests(self) -> int:
        return sum(isinstance(f, codec.IdentifyFrame) for f in self.sent())


def assert_nothing_but_requests_sent(stream: Stream) -> None:
    assert stream.sent() and all(isinstance(f, codec.IdentifyFrame) for f in stream.sent())


def test_another_protocol_version_is_refused_and_nothing_but_identity_requests_is_sent():
    stream = Unidentified()
    stream.identify(codec.IdentityFrame(2, codec.BOARD_ATMEGA328P, 1, 0x0123456789ABCDEF))
    assert stream.link.state == LinkState.REFUSED
    reason = "the firmware speaks protocol version 2, this host needs version 1"
    assert stream.link.identity_refusal == reason
    stream.feed(*(sensor_frame(k) for k in range(20)))
    assert stream.link.command(0, 0.014, True, 0) == "unidentified"
    assert not stream.link.disable()
    assert not stream.samples and stream.link.counters.unidentified_frames == 20
    assert_nothing_but_requests_sent(stream)
    assert len(stream.lines("error", reason)) == 1, stream.logs
    stream.identify(codec.IdentityFrame(2, codec.BOARD_ATMEGA328P, 1, 0x0123456789ABCDEF))
    assert len(stream.lines("error", reason)) == 1, "the same refusal logged again"
    (report, leg) = diagnose(stream.link.snapshot(), None, stream.driver, ["hip"], True)
    assert report.level == ERROR and f"firmware refused: {reason}" in report.message
    values = dict(report.values)
    assert (values["firmware_protocol_version"], values["firmware_build_id"]) == (
        "2", "0123456789abcdef")
    assert leg.level == ERROR  # active, valve state unknown


def test_the_expected_build_is_taken_and_any_other_refused():
    stream = Unidentified(firmware_build_id="0123456789abcdef")
    stream.identify(codec.IdentityFrame(1, codec.BOARD_ATMEGA328P, 1, 0x0123456789ABCDEE))
    assert stream.link.state == LinkState.REFUSED and stream.configs_sent() == 0
    assert stream.link.identity_refusal == ("the firmware is build 0123456789abcdee, expected "
                                            "build 0123456789abcdef")
    stream.identify(codec.IdentityFrame(1, codec.BOARD_ATMEGA328P, 2, 0x0123456789ABCDEF))
    assert stream.link.identity_refusal == ("the firmware was built for 2 leg(s), this host "
                                            "serves 1")
    # The board reflashed and restarted: its boot identity is checked again, and taken.
    stream.identify(codec.IdentityFrame(1, codec.BOARD_ATMEGA328P, 1, 0x0123456789ABCDEF))
    assert stream.link.state == LinkState.WAITING and stream.configs_sent() == 1
    stream.feed(*(sensor_frame(k) for k in range(5)))
    assert stream.sequences() == [0, 1, 2, 3, 4] and stream.link.state == LinkState.STREAMING
    assert stream.link.command(0, 0.014, True, 4) == ""


def test_no_identity_within_the_timeout_is_refused_and_the_request_repeated():
    stream = Unidentified(identity_timeout_ms=500.0)
    for _ in range(10):  # 1 s of silence, one reader step every 0.1 s
        stream.wait(0.1)
        stream.link._step()
    assert stream.link.state == LinkState.REFUSED
    assert "no identity frame within 500 ms" in stream.link.identity_refusal
    # Asked at the opening and every IDENTIFY_RETRY_S (0.2 s) since: 1 + 5 requests.
    assert stream.requests() == 6 and stream.configs_sent() == 0
    assert len(stream.lines("error", "no identity frame within 500 ms")) == 1
    stream.identify()  # a firmware that came up late
    assert stream.link.state == LinkState.WAITING and stream.configs_sent() == 1


def test_the_emulator_answers_the_identity_and_a_refused_one_keeps_its_valves_safe(tmp_path):
    config = load_config(CONFIG_DIR)
    driver = load_driver_config(DRIVER_FILE)
    emulator = ArduinoEmulator(config, driver, n_legs=1, link=tmp_path / "arduino")
    emulator.identity = codec.IdentityFrame(2, codec.BOARD_OTHER, 1, 0)
    port = emulator.start()
    link = SerialLink(dataclasses.replace(driver, port=port), 1, emulator.period_us, [CENTRE_A],
                      lambda sample: None)
    link.start()
    try:
        wait_for(lambda: link.state == LinkState.REFUSED, 10.0, "the refusal")
        ticks = emulator.counters.ticks
        wait_for(lambda: emulator.counters.ticks > ticks + 100, 10.0, "100 more ticks")
        assert link.command(0, 0.014, True, 0) == "unidentified"
        assert emulator.counters.configs == 0 and emulator.counters.commands == 0
        assert emulator.supervisor.safe_mask == 1 and not emulator.supervisor.configured
        assert link.counters.frames == 0 and link.counters.identities_refused >= 1
        emulator.identity = codec.IdentityFrame(1, codec.BOARD_OTHER, 1, 0)
        emulator.control("unplug 0.2 reset")  # restarted with a firmware of this version
        wait_for(lambda: link.state == LinkState.STREAMING, 10.0, "the stream")
        # The emulator counts the configuration when its next tick reads it: maybe after
        # the link has seen a sensor frame of the restarted Arduino.
        wait_for(lambda: emulator.counters.configs >= 1, 10.0, "the configuration applied")
    finally:
        link.stop()
        emulator.stop()
