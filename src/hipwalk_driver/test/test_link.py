"""SerialLink against the emulator over a real pseudo-terminal (no ROS).

One emulator (two legs, in this process) and one link serve the tests in
order; each test starts from a clean, streaming link. Realtime: the checks
are robust properties (counters move, states are reached); the one timing
that is asserted is the failsafe's bound, on the emulator's own clock
(exact) and on the wall clock (with a stated margin).
"""
from __future__ import annotations

import dataclasses
import math
import os
import threading
import time

import pytest
import serial

from hipwalk_control.params import load_config
from hipwalk_driver import codec
from hipwalk_driver.calibration import load_driver_config
from hipwalk_driver.emulator import ArduinoEmulator
from hipwalk_driver.link import ERROR, OK, WARN, ArduinoClock, LinkState, SerialLink, diagnose

CENTRE_A = 0.012


def wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.005)


class Rig:
    def __init__(self, tmp_path, start_us: int = 0) -> None:
        self.config = load_config()
        driver = load_driver_config()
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
        self.emulator.clear_faults()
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
    from hipwalk_sim.simulated_leg import SimulatedLeg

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
    rig.emulator.set_faults(corrupt=0.2)
    start = rig.count()
    wait_for(lambda: rig.link.counters.crc_failures > before.crc_failures + 10
             and rig.count() > start + 300, 10.0, "corrupted frames")
    rig.emulator.clear_faults()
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
    rig.emulator.set_faults(drop=0.1)
    wait_for(lambda: rig.link.counters.frames_lost > before.frames_lost + 20, 10.0, "lost frames")
    rig.emulator.clear_faults()
    rig.streaming()
    now = rig.link.counters
    # Every dropped frame is a lost one, and a drop is not a corruption.
    assert now.frames_lost - before.frames_lost == rig.emulator.counters.frames_dropped - dropped
    assert now.sequence_gaps > before.sequence_gaps
    assert (now.crc_failures, now.framing_errors) == (before.crc_failures, before.framing_errors)


def test_a_stalled_stream_is_an_error_and_streaming_resumes(rig):
    rig.streaming()
    before = rig.link.snapshot()
    rig.emulator.stall(0.5)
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
    rig.emulator.unplug(0.6, reset=reset)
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

    monkeypatch.setattr("hipwalk_driver.link.os.write", late_write)
    try:
        SerialLink._write_all(port, b"\x01\x02\x03\x00")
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
            SerialLink._write_all(port, b"\x01" * 64)
    finally:
        port.close()
