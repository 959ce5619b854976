"""The Arduino emulator without a host: frames, clock, end stops, control commands."""
from __future__ import annotations

import os
import select
import time

import pytest

from hipwalk_control.geometry import piston_position
from hipwalk_control.params import kernel_params, load_config
from hipwalk_driver import codec
from hipwalk_driver.calibration import load_driver_config
from hipwalk_driver.emulator import ArduinoEmulator


@pytest.fixture
def emulator(tmp_path):
    records = []
    emu = ArduinoEmulator(load_config(), load_driver_config(), n_legs=1, link=tmp_path / "ard",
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
        ready, _, _ = select.select([emu._slave], [], [], 0.05)
        if ready:
            try:
                frames += decoder.feed(os.read(emu._slave, 4096))
            except BlockingIOError:
                pass
    return frames


def test_frames_carry_sequence_and_the_wrapping_microsecond_clock(emulator):
    os.set_blocking(emulator._slave, False)
    for _ in range(5):
        emulator.tick()
    frames = read_frames(emulator, expected=5)
    assert [f.seq for f in frames] == [0, 1, 2, 3, 4]
    # start_us = 2^32 - 2000: the third sample is at 0 after the wrap.
    assert [f.t_us for f in frames] == [(1 << 32) - 2000, (1 << 32) - 1000, 0, 1000, 2000]
    assert all(f.safe_mask == 1 and not f.status & codec.STATUS_CONFIGURED for f in frames)
    assert emulator.link.is_symlink() and os.path.realpath(emulator.link) == emulator.slave_name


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
                            emulator.clock_us, 0)
            emulator.tick()
        assert piston_position(emulator._plants[0].theta1_rad, act) == pytest.approx(end, abs=1e-9)
        p1, p2 = emulator._plants[0].state[4], emulator._plants[0].state[5]
        # Pressed on the cap: the filled chamber near supply, the other near ambient.
        high, low = (p1, p2) if setpoint else (p2, p1)
        assert high == pytest.approx(config.actuator.supply_pressure_pa, rel=0.05)
        assert low < 1.3 * config.actuator.ambient_pressure_pa
    assert emulator.counters.end_stops > 0 and emulator.counters.plant_failures == 0


def test_control_commands_switch_the_faults(emulator):
    assert emulator.control("corrupt 0.5") == "ok" and emulator.corrupt_rate == 0.5
    assert emulator.control("drop 0.25") == "ok" and emulator.drop_rate == 0.25
    assert emulator.control("drop 2") .startswith("bad command")
    assert emulator.control("unplug 0.1 reboot").startswith("unknown command")
    assert emulator.control("clear") == "ok" and (emulator.corrupt_rate, emulator.drop_rate) == (0, 0)
    assert [r["command"] for r in emulator.records if r["event"] == "fault"] == [
        "corrupt 0.5", "drop 0.25", "clear"]
