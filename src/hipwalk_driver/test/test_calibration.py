"""driver.yaml: loading, calibration maps, command limits, the serial byte budget."""
from __future__ import annotations

import math

import pytest

from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import ConfigError
from source_tree import CONFIG_DIR, DRIVER_FILE
from hipwalk_driver.core import calibration as cal
from hipwalk_driver.core.calibration import load_driver_config, sanitize_current


def test_driver_yaml_loads_with_two_leg_slots_and_the_documented_failsafe():
    config = load_driver_config(DRIVER_FILE)
    assert len(config.calibration) == 2
    assert config.watchdog_ms == 50
    assert config.baud == 1_000_000
    assert (config.current_min_a, config.current_max_a) == (0.004, 0.020)


def test_every_driver_key_has_a_description():
    comments = cal.yaml_comments(DRIVER_FILE)
    flat = cal.flatten(cal.load_driver_sections(DRIVER_FILE))
    top_level = [k for k in flat if k.count(".") == 1]
    assert top_level and all(k in comments for k in top_level), set(top_level) - set(comments)


@pytest.mark.parametrize("override, words", [
    ({"watchdog_ms": 51}, "watchdog_ms must be <= 50"),
    ({"baud": 0}, "baud must be a positive integer"),
    ({"current_max_a": 0.001}, "current_max_a must exceed"),
    ({"calibration.leg0.valve.gain_counts_per_a": 0.0}, "must not be 0"),
    ({"calibration.leg1.knee_angle.offset_rad": math.nan}, "finite"),
    ({"calibration.leg0.valve.offset_counts": 1000.0}, "outside the 12-bit DAC range"),
])
def test_invalid_values_are_refused_with_their_reason(override, words):
    with pytest.raises(ConfigError, match=words):
        load_driver_config(DRIVER_FILE, overrides=override)


def test_unknown_and_missing_keys_are_errors(tmp_path):
    text = DRIVER_FILE.read_text()
    (tmp_path / "extra.yaml").write_text(text.replace("      baud: 1000000",
                                                      "      baud: 1000000\n      bauds: 1"))
    with pytest.raises(ConfigError, match="unknown key.*bauds"):
        load_driver_config(tmp_path / "extra.yaml")
    (tmp_path / "missing.yaml").write_text(
        text.replace("            offset_m: 0.0             # piston position at 0 counts, m "
                     "from retracted\n", ""))
    with pytest.raises(ConfigError, match="missing key.*offset_m"):
        load_driver_config(tmp_path / "missing.yaml")


def test_sensor_calibration_round_trips_every_count_and_matches_the_simulated_adc():
    leg = load_driver_config(DRIVER_FILE).calibration[0]
    sensors = load_config(CONFIG_DIR).sensors
    top = 2 ** sensors.adc_bits - 1
    for counts in (0, 1, 511, 512, top):
        si = leg.to_si((counts, counts, counts, counts))
        assert leg.to_adc(*si, bits=sensors.adc_bits) == (counts,) * 4
    # The defaults describe the simulated rig's ADC: full scale = sim.yaml's ranges.
    p_top, _, x_top, knee_top = leg.to_si((top, top, top, top))
    assert p_top == pytest.approx(sensors.pressure_max_pa, rel=1e-12)
    assert x_top == pytest.approx(sensors.position_range_m, rel=1e-12)
    assert knee_top == pytest.approx(sensors.knee_range_rad / 2, rel=1e-12)
    # Out-of-range values clip to the ADC's ends.
    assert leg.to_adc(-1e9, 1e9, 1.0, -10.0, bits=10) == (0, top, top, 0)


def test_valve_calibration_maps_the_current_loop_onto_the_dac():
    config = load_driver_config(DRIVER_FILE)
    valve = config.calibration[0].valve
    # 4..20 mA onto 0..4095: 12 mA is 2047.5 counts, rounded half up to 2048.
    assert valve.to_counts(0.004, 12) == 0
    assert valve.to_counts(0.020, 12) == 4095
    assert valve.to_counts(0.012, 12) == 2048
    assert valve.to_current(2048) == pytest.approx(0.012 + 0.5 / 255937.5, abs=1e-12)
    assert config.dac_range(1) == (0, 4095)
    # The safe set-point's half-count error moves the spool far less than the overlap.
    act = load_config(CONFIG_DIR).actuator
    spool_error_m = act.spool_max_m * (valve.to_current(2048) - 0.012) / act.valve_current_span_a
    assert abs(spool_error_m) < act.spool_overlap_m / 10


@pytest.mark.parametrize("current, expected", [
    (0.012, (0.012, "")),
    (0.0, (0.004, "clamped")),
    (1.0, (0.020, "clamped")),
    (math.nan, (None, "non-finite")),
    (math.inf, (None, "non-finite")),
    (-math.inf, (None, "non-finite")),
])
def test_commands_are_clamped_or_refused(current, expected):
    assert sanitize_current(current, load_driver_config(DRIVER_FILE)) == expected


def test_the_baud_rate_must_carry_1khz_frames_with_margin():
    # Count the bytes from the layout (docs/PROTOCOL.md): 20-byte header, 8 per leg,
    # 2 CRC, 1 COBS code, 1 delimiter; 10 bits per byte (8N1).
    for legs in (1, 2):
        up = (20 + 8 * legs + 2 + 1 + 1) * 10 * 1000
        down = legs * (10 + 2 * legs + 2 + 1 + 1) * 10 * 1000
        assert cal.required_bit_rate(legs, 1000.0) == max(up, down)
    assert cal.required_bit_rate(2, 1000.0) == 400_000
    with pytest.raises(ConfigError, match="cannot carry"):
        cal.check_bandwidth(115_200, 1, 1000.0)
    with pytest.raises(ConfigError, match="cannot carry"):
        cal.check_bandwidth(500_000, 2, 1000.0)  # 80 % load: no margin
    cal.check_bandwidth(1_000_000, 2, 1000.0)
