"""The rig check's judgments on scripted frames, its limits, and the emulator's rig faults.

The whole tool against the emulator (each fault in turn) and the real
firmware under simavr: tests/test_rig_check_tool.py.
"""
from __future__ import annotations

import dataclasses

import pytest

from hipwalk_control.core import safety
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import ConfigError
from hipwalk_driver.core import codec
from hipwalk_driver.core import rig_check as rc
from hipwalk_driver.core.calibration import SENSORS, load_driver_config, load_driver_config_files
from hipwalk_driver.core.emulator import ArduinoEmulator
from source_tree import CONFIG_DIR, DRIVER_FILE
from test_link import Stream

PERIOD_US = 1000
LIMITS_FILE = CONFIG_DIR / rc.LIMITS_FILE
LIMITS = rc.load_limits(LIMITS_FILE)
DRIVER = load_driver_config(DRIVER_FILE)
CONFIG = load_config(CONFIG_DIR)
RANGES = [safety.sample_limits(CONFIG).ranges[name] for name in safety.SENSOR_FIELDS]


def frame(seq: int, t_us: int | None = None, counts=(512, 512, 512, 512), safe: int = 1,
          watchdog: int = 0, cmd_seq: int = 0, status: int = codec.STATUS_CONFIGURED
          ) -> codec.SensorFrame:
    return codec.SensorFrame(seq=seq & 0xFFFFFFFF,
                             t_us=(seq * PERIOD_US if t_us is None else t_us) & 0xFFFFFFFF,
                             status=status, safe_mask=safe, watchdog_mask=watchdog, rx_errors=0,
                             cmd_seq=cmd_seq, legs=(tuple(counts),))


def by_check(lines):
    return {line.check: line for line in lines}


# --- limits -----------------------------------------------------------------------------

def test_the_limits_come_from_rig_check_yaml_and_a_params_file_overrides_single_keys(tmp_path):
    assert LIMITS.rest_frames >= 10 and LIMITS.valve_step_a > 0
    mine = tmp_path / "mine.yaml"
    mine.write_text("/**:\n  ros__parameters:\n    rig_check:\n      jitter_max_us: 20.0\n"
                    "    driver:\n      watchdog_ms: 40\n")
    limits = rc.load_limits(LIMITS_FILE, [mine])
    assert limits.jitter_max_us == 20.0 and limits.rest_frames == LIMITS.rest_frames
    assert load_driver_config_files(DRIVER_FILE, [mine]).watchdog_ms == 40
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    rig_check:\n      jitter_us: 20.0\n")
    with pytest.raises(ConfigError, match="unknown parameter 'rig_check.jitter_us'"):
        rc.load_limits(LIMITS_FILE, [bad])
    bad.write_text("/**:\n  ros__parameters:\n    rig_check:\n      rest_frames: -1\n")
    with pytest.raises(ConfigError, match=r"rig_check.rest_frames must be >= 10, got -1"):
        rc.load_limits(LIMITS_FILE, [bad])


def test_a_calibration_file_replaces_single_keys_and_an_unknown_one_is_refused(tmp_path):
    mine = tmp_path / "cal.yaml"
    mine.write_text("/**:\n  ros__parameters:\n    driver:\n      calibration:\n        leg0:\n"
                    "          piston_position:\n            offset_m: 0.001\n")
    driver = load_driver_config_files(DRIVER_FILE, [mine])
    assert driver.calibration[0].piston_position.offset_m == 0.001
    assert driver.calibration[0].knee_angle == DRIVER.calibration[0].knee_angle
    mine.write_text("/**:\n  ros__parameters:\n    driver:\n      calibration:\n        leg0:\n"
                    "          piston:\n            offset_m: 0.001\n")
    with pytest.raises(ConfigError, match="unknown parameter 'driver.calibration.leg0.piston"):
        load_driver_config_files(DRIVER_FILE, [mine])


# --- sensors ----------------------------------------------------------------------------

def test_a_sensor_at_a_rail_out_of_range_or_noisy_fails_its_own_line():
    healthy = [frame(k, counts=(333 + k % 2, 358, 514, 511)) for k in range(100)]
    lines = rc.judge_sensors(healthy, 0, DRIVER.calibration[0], RANGES, 10, LIMITS)
    assert [line.check for line in lines] == [f"sensor leg0 {name}" for name in SENSORS]
    assert all(line.passed for line in lines), lines
    dead = [frame(k, counts=(333, 358, 514, 0)) for k in range(100)]
    saturated = [frame(k, counts=(1023, 358, 514, 511)) for k in range(100)]
    noisy = [frame(k, counts=(333, 358 + (40 if k % 2 else -40), 514, 511)) for k in range(100)]
    for frames, failing in ((dead, "knee_angle"), (saturated, "chamber_1_pressure"),
                            (noisy, "chamber_2_pressure")):
        lines = rc.judge_sensors(frames, 0, DRIVER.calibration[0], RANGES, 10, LIMITS)
        assert [line.check for line in lines if not line.passed] == [f"sensor leg0 {failing}"]
    # Within the counts but outside what the sensor can report (a calibration gone wrong).
    wrong = dataclasses.replace(DRIVER.calibration[0], piston_position=dataclasses.replace(
        DRIVER.calibration[0].piston_position, offset_m=0.5))
    lines = rc.judge_sensors(healthy, 0, wrong, RANGES, 10, LIMITS)
    assert [line.check for line in lines if not line.passed] == ["sensor leg0 piston_position"]
    assert "out of range" in lines[2].measured


# --- the stream ---------------------------------------------------------------------------

def test_rate_jitter_and_losses_are_judged_on_the_arduinos_clock_across_its_wrap():
    start = (1 << 32) - 50_000  # the 32-bit clock wraps inside the window
    healthy = [frame(k, t_us=start + k * PERIOD_US + (4 if k % 3 else 0)) for k in range(500)]
    assert all(line.passed for line in rc.judge_stream(healthy, PERIOD_US, LIMITS))
    slow = [frame(k, t_us=start + 2 * k * PERIOD_US) for k in range(500)]
    jittery = [frame(k, t_us=start + k * PERIOD_US + (300 if k % 2 else -300)) for k in range(500)]
    lossy = [f for f in healthy if f.seq % 20]
    overrun = [dataclasses.replace(f, status=f.status | codec.STATUS_OVERRUN) if f.seq % 20 == 0
               else f for f in healthy]
    for frames, failing in ((slow, "sample rate"), (jittery, "sample jitter"),
                            (lossy, "frames lost"), (overrun, "frames lost")):
        lines = rc.judge_stream(frames, PERIOD_US, LIMITS)
        assert [line.check for line in lines if not line.passed] == [failing], lines
    assert by_check(rc.judge_stream(slow, PERIOD_US, LIMITS))["sample rate"].measured \
        == "500.00 Hz"


# --- the watchdog -------------------------------------------------------------------------

def watchdog_frames(applied_at: int, trips_at: int | None, bit: bool = True, end: int = 150):
    """Frames from the one the last command answered (seq 0): the command shows applied
    at frame ``applied_at``, the leg safe from ``trips_at`` (None: never)."""
    frames = []
    for k in range(end):
        safe = trips_at is not None and k >= trips_at
        frames.append(frame(k, cmd_seq=0 if k >= applied_at else 0xFFFFFFFF,
                            safe=1 if safe else 0, watchdog=1 if safe and bit else 0))
    return frames


@pytest.mark.parametrize("applied_at, trips_at, passes", [
    # (51 ms by the frames is the emulator's: applied at the next tick, safe 51 ms later)
    (1, 52, True),    # 51 ms by the frames: 49..53 ms
    (2, 52, True),    # 50 ms by the frames (the firmware's echo a frame later)
    (1, 54, True),    # 53 ms by the frames: 51..55 ms, not certainly past 51.5 ms
    (1, 55, False),   # 54 ms by the frames: more than 52 ms, late
    (1, 60, False),
    (1, 39, False),   # 38 ms by the frames: less than 40 ms, early
])
def test_the_watchdog_is_timed_from_the_status_to_within_a_frame_and_a_period(
        applied_at, trips_at, passes):
    line = rc.judge_watchdog(watchdog_frames(applied_at, trips_at), 0, 0, 50, PERIOD_US, 0.5)
    assert line.passed is passes, line


def test_the_watchdog_bound_takes_a_late_status_from_the_next_frames_sample():
    """A loop that got to frame E's status late (the next sample 4 ms on, as the
    firmware under simavr showed after a burst of commands): the command may have
    taken effect up to that next sample, so 54 ms from t_E is not certainly late."""
    frames = watchdog_frames(1, 52)
    late = [f if f.seq < 2 else dataclasses.replace(f, t_us=f.t_us + 3 * PERIOD_US)
            for f in frames]
    assert rc.judge_watchdog(late, 0, 0, 50, PERIOD_US, 0.5).passed
    # ... but a watchdog 4 ms late with every frame on time still fails.
    assert not rc.judge_watchdog(watchdog_frames(1, 56), 0, 0, 50, PERIOD_US, 0.5).passed


def test_a_watchdog_that_never_fires_or_a_safe_state_without_its_bit_fails():
    never = rc.judge_watchdog(watchdog_frames(1, None), 0, 0, 50, PERIOD_US, 0.5)
    assert not never.passed and "still active" in never.measured
    no_bit = rc.judge_watchdog(watchdog_frames(1, 52, bit=False), 0, 0, 50, PERIOD_US, 0.5)
    assert not no_bit.passed and "without the watchdog bit" in no_bit.measured
    unseen = rc.judge_watchdog(watchdog_frames(1, 52)[:1], 0, 0, 50, PERIOD_US, 0.5)
    assert not unseen.passed


# --- the e-stop ---------------------------------------------------------------------------

def estop_record(comes_back: bool, echo_delay: int = 0, safe_delay: int = 0) -> rc.EstopRecord:
    """Frame k echoes the command answering k - 1 as applied (``cmd_seq``), but the
    e-stop's echo comes ``echo_delay`` frames late (a host or line that lagged), and
    the leg shows safe ``safe_delay`` frames after that echo."""
    enabled = tuple(frame(k, safe=0, cmd_seq=k - 1) for k in range(20))
    echo = 21 + echo_delay
    held = tuple(frame(k, cmd_seq=19 if k < echo else k - 1,
                       safe=0 if k < echo + safe_delay
                       or (comes_back and k > echo + safe_delay and k % 2 == 0) else 1)
                 for k in range(20, 61))
    released = tuple(frame(k, safe=1 if k == 61 else 0, cmd_seq=k - 1) for k in range(61, 65))
    return rc.EstopRecord(enabled, 20, held, 61, released)


def test_the_estop_must_make_the_leg_safe_hold_it_through_stale_set_points_and_release():
    assert rc.judge_estop(estop_record(False), 0, LIMITS).passed
    unlatched = rc.judge_estop(estop_record(True), 0, LIMITS)
    assert not unlatched.passed and "active in 20 of 40" in unlatched.measured
    # Timed from the frame that shows the e-stop applied: a host three frames late
    # passes, an Arduino that takes 4 ms once it has the e-stop fails.
    late_host = rc.judge_estop(estop_record(False, echo_delay=3), 0, LIMITS)
    assert late_host.passed and "safe after 0.0 ms" in late_host.measured
    slow = rc.judge_estop(estop_record(False, safe_delay=4), 0, LIMITS)
    assert not slow.passed and "safe after 4.0 ms" in slow.measured
    unechoed = dataclasses.replace(estop_record(False), held=tuple(
        dataclasses.replace(f, cmd_seq=19) for f in estop_record(False).held))
    assert "no frame echoes" in rc.judge_estop(unechoed, 0, LIMITS).measured
    record = estop_record(False)
    never_safe = dataclasses.replace(record, held=tuple(dataclasses.replace(f, safe_mask=0)
                                                        for f in record.held))
    assert not rc.judge_estop(never_safe, 0, LIMITS).passed
    stuck = dataclasses.replace(record, released=tuple(dataclasses.replace(f, safe_mask=1)
                                                       for f in record.released))
    line = rc.judge_estop(stuck, 0, LIMITS)
    assert not line.passed and "not released" in line.measured


# --- valve directions ---------------------------------------------------------------------

def test_each_valve_direction_must_move_the_piston_the_expected_way_beyond_the_noise():
    def runs(up_m: float, down_m: float) -> list[rc.ValveRun]:
        return [rc.ValveRun(+1, 0.05, 0.05 + up_m, 0.2, "travel"),
                rc.ValveRun(-1, 0.05 + up_m, 0.05 + up_m + down_m, 0.2, "travel")]

    assert rc.judge_valve(runs(0.008, -0.007), 0, 2e-5, LIMITS).passed
    reversed_ = rc.judge_valve(runs(-0.008, 0.007), 0, 2e-5, LIMITS)
    assert not reversed_.passed and reversed_.measured.count("wrong way") == 2
    one_dead = rc.judge_valve(runs(0.008, -0.0001), 0, 2e-5, LIMITS)
    assert not one_dead.passed and "no motion" in one_dead.measured
    # The noise sets the bar when it is above the minimum travel.
    assert not rc.judge_valve(runs(0.008, -0.007), 0, 1e-3, LIMITS).passed
    assert not rc.judge_valve(runs(0.008, -0.007)[:1], 0, 2e-5, LIMITS).passed


def test_the_table_has_a_line_per_check_with_its_result():
    table = rc.format_table([rc.Line("link", "configured", "within 5 s", True),
                             rc.not_run("watchdog leg0", "-", "no frame")])
    lines = table.splitlines()
    assert lines[0].split() == ["check", "measured", "limit", "result"]
    assert lines[2].startswith("link") and lines[2].endswith("PASS")
    assert "not run: no frame" in lines[3] and lines[3].endswith("FAIL")


# --- the link's stale set-point -----------------------------------------------------------

def test_a_stale_set_point_goes_out_enabled_without_its_fresh_bit():
    stream = Stream()
    stream.link.command(0, 0.013, True, 0, fresh=False)
    stream.link.command(0, 0.013, True, 0)
    stale, fresh = [f for f in stream.sent() if isinstance(f, codec.CommandFrame)][-2:]
    assert stale.enable_mask == 1 and stale.fresh_mask == 0
    assert fresh.enable_mask == 1 and fresh.fresh_mask == 1
    assert stale.setpoints == fresh.setpoints and stale.heartbeat != fresh.heartbeat


# --- the emulator's rig faults --------------------------------------------------------------

@pytest.fixture(scope="module")
def emulator():
    return ArduinoEmulator(CONFIG, DRIVER, n_legs=1)


def configure(emu: ArduinoEmulator) -> int:
    safe = DRIVER.calibration[0].valve.to_counts(CONFIG.actuator.valve_current_center_a,
                                                 DRIVER.dac_bits)
    low, high = DRIVER.dac_range(0)
    assert emu.supervisor.on_config(codec.ConfigFrame(1, DRIVER.watchdog_ms, PERIOD_US,
                                                      ((safe, low, high),)))
    return safe


def test_rig_faults_are_control_words_and_clear_switches_them_off(emulator):
    for word in ("sensor 0 knee_angle 0", "slow 3", "jitter 200", "watchdog late 5",
                 "watchdog never", "reversed 0", "estop unlatched"):
        assert emulator.control(word) == "ok", word
    for word in ("sensor 1 knee_angle 0", "sensor 0 knee 0", "sensor 0 knee_angle 1024",
                 "slow 0", "jitter 600", "watchdog late", "watchdog sometimes", "reversed 3",
                 "estop"):
        assert emulator.control(word).startswith("bad command"), word
    emulator.control("clear")
    assert emulator.rig_faults.counts(0, (1, 2, 3, 4)) == (1, 2, 3, 4)
    assert not emulator.rig_faults.frame_skipped(1) and emulator.rig_faults.stamp(1234) == 1234
    assert not emulator.rig_faults.watchdog_off and not emulator.rig_faults.reversed_legs


def test_the_watchdog_faults_delay_or_stop_the_supervisors_safe_state(emulator):
    safe = configure(emulator)
    for heartbeat, (word, trips) in enumerate((("clear", 51), ("watchdog late 5", 56),
                                                ("watchdog never", None))):
        emulator.control("clear")
        emulator.control(word)
        configure(emulator)
        emulator.supervisor.on_command(codec.CommandFrame(0, 10 + heartbeat, 1, 1,
                                                          (safe + 100,)), 0)
        tripped = None
        for k in range(1, 200):  # one tick a millisecond, the command at 0
            emulator.rig_faults.watchdog_tick(emulator.supervisor, k * 1000)
            if emulator.supervisor.safe_mask & 1:
                tripped = k
                break
        assert tripped == trips, word
    emulator.control("clear")


def test_a_reversed_valve_mirrors_the_set_point_and_an_unlatched_estop_takes_stale_ones(emulator):
    emulator.control("clear")
    safe = configure(emulator)
    emulator.supervisor.on_command(codec.CommandFrame(0, 1, 1, 1, (safe + 100,)), 0)
    assert emulator.rig_faults.valve_output(emulator.supervisor, 0) == safe + 100
    emulator.control("reversed 0")
    assert emulator.rig_faults.valve_output(emulator.supervisor, 0) == safe - 100
    stale = codec.CommandFrame(1, 3, 1, 0, (safe + 100,))
    for word, comes_back in (("clear", False), ("estop unlatched", True)):
        emulator.control(word)
        emulator.supervisor.on_command(codec.CommandFrame(1, 2, 0, 0, (safe,)), 0)  # the e-stop
        assert emulator.supervisor.safe_mask & 1
        emulator._apply(stale, 1000, 0)
        assert (not emulator.supervisor.safe_mask & 1) is comes_back, word
    emulator.control("clear")
