"""The Arduino emulator without a host: frames, clock, end stops, control commands."""
from __future__ import annotations

import os
import select
import time

import pytest

from hipwalk_control.core.geometry import piston_position
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import kernel_params
from source_tree import CONFIG_DIR, DRIVER_FILE
from hipwalk_driver.core import codec, host_lockstep
from hipwalk_driver.core.calibration import load_driver_config
from hipwalk_driver.core.emulator import ArduinoEmulator

CONFIG = load_config(CONFIG_DIR)
DRIVER = load_driver_config(DRIVER_FILE)


@pytest.fixture
def emulator(tmp_path):
    records = []
    emu = ArduinoEmulator(CONFIG, DRIVER, n_legs=1, link=tmp_path / "ard",
                          start_us=(1 << 32) - 2000, on_record=records.append)
    emu.open_port()
    emu.records = records
    try:
        yield emu
    finally:
        emu.close_port()


def read_frames(emu: ArduinoEmulator, expected: int, timeout_s: float = 5.0) -> list[codec.Frame]:
    """Read from the pty until ``expected`` frames arrived (a pty may hand them over in parts)."""
    decoder = codec.FrameDecoder(skip_partial=False)
    frames: list[codec.Frame] = []
    deadline = time.monotonic() + timeout_s
    while len(frames) < expected and time.monotonic() < deadline:
        ready, _, _ = select.select([emu.pty.slave], [], [], 0.05)
        if ready:
            try:
                frames += decoder.feed(os.read(emu.pty.slave, 4096))
            except BlockingIOError:
                pass
    return frames


def test_frames_carry_sequence_and_the_wrapping_microsecond_clock(emulator):
    os.set_blocking(emulator.pty.slave, False)
    for _ in range(5):
        emulator.tick()
    identity, *frames = read_frames(emulator, expected=6)
    assert identity == emulator.identity  # at boot, before the first sample, as setup() does
    assert [f.seq for f in frames] == [0, 1, 2, 3, 4]
    # start_us = 2^32 - 2000: the third sample is at 0 after the wrap.
    assert [f.t_us for f in frames] == [(1 << 32) - 2000, (1 << 32) - 1000, 0, 1000, 2000]
    assert all(f.safe_mask == 1 and not f.status & codec.STATUS_CONFIGURED for f in frames)
    assert emulator.link.is_symlink() and os.path.realpath(emulator.link) == emulator.pty.slave_name


def test_an_identify_request_is_answered_at_the_next_tick_and_an_identity_from_the_host_refused(
        emulator):
    os.set_blocking(emulator.pty.slave, False)
    emulator.tick()
    assert isinstance(read_frames(emulator, expected=2)[0], codec.IdentityFrame)  # the boot's
    emulator.identity = codec.IdentityFrame(2, codec.BOARD_ATMEGA328P, 1, 0x0123456789ABCDEF)
    os.write(emulator.pty.slave, codec.encode(codec.IdentifyFrame()))
    emulator.tick()
    emulator.tick()
    answer, first, second = read_frames(emulator, expected=3)
    assert answer == emulator.identity  # any version: the layout never changes
    assert isinstance(first, codec.SensorFrame) and first.rx_errors == 0
    os.write(emulator.pty.slave, codec.encode(emulator.identity))  # the host never sends one
    emulator.tick()
    (frame,) = read_frames(emulator, expected=1)
    assert isinstance(frame, codec.SensorFrame) and frame.rx_errors == 1


def test_the_cylinder_end_caps_stop_the_piston_and_keep_the_gas_consistent(emulator):
    config = emulator.config
    act = kernel_params(config.actuator)
    safe = emulator.driver.calibration[0].valve.to_counts(config.actuator.valve_current_center_a,
                                                          emulator.driver.dac_bits)
    emulator._apply(codec.ConfigFrame(1, 50, 1000, ((safe, 0, 4095),)), 0, 0)
    heartbeat = 0
    for setpoint, end in ((4095, config.actuator.stroke_m), (0, 0.0)):
        for _ in range(700):  # full flow one way for 0.7 s: the piston hits the cap
            heartbeat = (heartbeat + 1) & 0xFF
            emulator._apply(codec.CommandFrame(0, heartbeat, 1, 1, (setpoint,)),
                            emulator.clock.clock_us, 0)
            emulator.tick()
        assert piston_position(emulator.rig.plants[0].theta1_rad, act) == pytest.approx(end, abs=1e-9)
        p1, p2 = emulator.rig.plants[0].state[4], emulator.rig.plants[0].state[5]
        # Pressed on the cap: the filled chamber near supply, the other near ambient.
        high, low = (p1, p2) if setpoint else (p2, p1)
        assert high == pytest.approx(config.actuator.supply_pressure_pa, rel=0.05)
        assert low < 1.3 * config.actuator.ambient_pressure_pa
    assert emulator.rig.counters.end_stops > 0 and emulator.rig.counters.plant_failures == 0


def test_control_commands_switch_the_faults(emulator):
    assert emulator.control("corrupt 0.5") == "ok" and emulator.faults.corrupt_rate == 0.5
    assert emulator.control("drop 0.25") == "ok" and emulator.faults.drop_rate == 0.25
    assert emulator.control("drop 2") .startswith("bad command")
    assert emulator.control("unplug 0.1 reboot").startswith("unknown command")
    assert emulator.control("clear") == "ok"
    assert (emulator.faults.corrupt_rate, emulator.faults.drop_rate) == (0, 0)
    assert [r["command"] for r in emulator.records if r["event"] == "fault"] == [
        "corrupt 0.5", "drop 0.25", "clear"]


# --- host lockstep -------------------------------------------------------------------

def test_an_answer_needs_a_fresh_set_point_for_every_leg_the_host_enables(tmp_path):
    emu = ArduinoEmulator(CONFIG, DRIVER, n_legs=2, host_lockstep_s=0.05)

    def answered(*frames: codec.CommandFrame) -> bool:
        return host_lockstep.answered(frames, 7, emu.n_legs)

    assert not answered()
    assert not answered(codec.CommandFrame(6, 1, 0b01, 0b01, (0, 0)))  # answers frame 6, not 7
    assert answered(codec.CommandFrame(7, 1, 0b01, 0b01, (0, 0)))      # the one enabled leg
    assert not answered(codec.CommandFrame(7, 1, 0b11, 0b01, (0, 0)))  # leg 1 still to come
    assert answered(codec.CommandFrame(7, 1, 0b11, 0b01, (0, 0)),
                    codec.CommandFrame(7, 2, 0b11, 0b10, (0, 0)))
    assert answered(codec.CommandFrame(8, 1, 0b00, 0b00, (0, 0)))      # all disabled: any frame
    assert answered(codec.ConfigFrame(1, 50, 1000, ((0, 0, 4095),) * 2),
                    codec.CommandFrame(7, 1, 0b10, 0b10, (0, 0)))
    with pytest.raises(ValueError):
        ArduinoEmulator(CONFIG, DRIVER, host_lockstep_s=-1.0)


def test_host_lockstep_holds_the_clock_for_each_answer_and_stalls_on_the_emulator_clock(
        tmp_path, monkeypatch):
    import tty

    records = []
    # Held at most 5 s per period: no wait below can outlast it, however loaded the machine.
    emu = ArduinoEmulator(CONFIG, DRIVER, n_legs=1, link=tmp_path / "ard",
                          host_lockstep_s=5.0, on_record=records.append)
    port = emu.start()
    host = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    tty.setraw(host)
    decoder = codec.FrameDecoder(skip_partial=True)

    def frames(wait_s: float, expected: int = 10 ** 9) -> list[codec.SensorFrame]:
        got: list[codec.Frame] = []
        deadline = time.monotonic() + wait_s
        while len(got) < expected and time.monotonic() < deadline:
            if select.select([host], [], [], 0.01)[0]:
                try:
                    got += decoder.feed(os.read(host, 4096))
                except BlockingIOError:
                    pass
        return [f for f in got if isinstance(f, codec.SensorFrame)]

    try:
        # Before the host speaks the emulator runs on its own (as an Arduino nobody listens to).
        assert len(frames(0.3)) > 20
        safe = emu.driver.calibration[0].valve.to_counts(emu.config.actuator.valve_current_center_a,
                                                         emu.driver.dac_bits)
        os.write(host, codec.encode(codec.ConfigFrame(1, 50, 1000, ((safe, 0, 4095),))))
        wait_for = time.monotonic() + 10.0
        seen: list[codec.SensorFrame] = []
        while emu.counters.configs == 0 and time.monotonic() < wait_for:
            seen += frames(0.01)
        assert emu.counters.configs == 1
        # The host has spoken: the tick that applied the configuration sends one frame (the
        # first CONFIGURED one), then holds for its answer.
        heard = seen + frames(0.3)
        configured = [f for f in heard if f.status & codec.STATUS_CONFIGURED]
        assert len(configured) == 1 and heard[-1] is configured[0]
        last = configured[0]
        assert not frames(0.3)  # still held (no answer), well inside the 5 s
        for heartbeat in range(1, 6):
            os.write(host, codec.encode(codec.CommandFrame(last.seq, heartbeat, 1, 1, (safe + 100,))))
            (answer,) = frames(10.0, expected=1)
            # One period later on the emulator's clock, whatever the wall clock did; applied.
            assert answer.seq == last.seq + 1 and answer.t_us - last.t_us == emu.period_us
            assert answer.cmd_seq == last.seq and answer.safe_mask == 0
            time.sleep(0.05)  # a slow host: the emulator's clock waits
            assert not frames(0.05)
            last = answer
        assert emu.counters.host_waits >= 5 and emu.counters.host_missed == 0
        # A timed fault counts on the emulator's clock: exactly 0.2 s x 1 kHz periods unsent.
        stalled = emu.counters.frames_stalled
        emu.faults.stall(0.2)
        os.write(host, codec.encode(codec.CommandFrame(last.seq, 6, 1, 1, (safe + 100,))))
        # No frame sent, nothing to hold for: the watchdog trips on the emulator's clock.
        after = frames(10.0, expected=1)
        assert after and after[0].t_us - last.t_us == 201 * emu.period_us
        assert emu.counters.frames_stalled - stalled == 200
        (trip,) = [e for e in emu.events if e.event == "safe" and e.reason == "watchdog"]
        assert 50.0 < trip.elapsed_ms <= 51.0
        # A host that stops answering: each period held up to S, a miss; gone after
        # HOST_GONE_S of misses (here 4 x 0.05 s), then the emulator's own clock (1 kHz).
        monkeypatch.setattr(host_lockstep, "HOST_GONE_S", 0.19)
        emu.host_lockstep_s = 0.05
        waits = emu.counters.host_waits
        os.write(host, codec.encode(codec.CommandFrame(after[0].seq, 7, 1, 1, (safe + 100,))))
        wait_for = time.monotonic() + 10.0
        while not emu.counters.host_gone and time.monotonic() < wait_for:
            frames(0.05)
        assert emu.counters.host_waits == waits + 1  # the frame after the stall, answered
        assert emu.counters.host_gone == 1 and emu.counters.host_missed == 4
        assert len(frames(0.3)) > 20
        assert [r for r in records if r["event"] == "host_gone"]
    finally:
        os.close(host)
        emu.stop()
