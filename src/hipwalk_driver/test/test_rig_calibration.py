"""The calibration's arithmetic, its refusals, the valve search, the rig actions of the emulator."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from hipwalk_control.core import params as P
from hipwalk_control.core.config import load_config
from source_tree import CALIBRATE_FILE, CONFIG_DIR, DRIVER_FILE
from hipwalk_driver.core import calibration as cal
from hipwalk_driver.core import rig_calibration as rc
from hipwalk_driver.tools.calibrate import (ANGLE_UNITS, PRESSURE_UNITS, LegResult,
                                      calibration_document, checked_config, parse_quantity)
from hipwalk_driver.core.emulator import ArduinoEmulator

SETTINGS = rc.load_settings(CALIBRATE_FILE)


def _point(step, mean, noise=0.3, n=1000):
    return rc.Point(step, mean, noise, n)


def test_two_points_give_the_line_through_them():
    offset, gain = rc.two_point(_point("a", 100.0), 1.0e5, _point("b", 500.0), 5.0e5, 50, 0.05)
    assert gain == pytest.approx(1000.0) and offset == pytest.approx(0.0, abs=1e-6)
    # An inverted sensor (counts fall as the value rises) is a negative gain, not an error.
    offset, gain = rc.two_point(_point("a", 800.0), 0.0, _point("b", 200.0), 0.1, 50, 0.05)
    assert gain == pytest.approx(-0.1 / 600) and offset + gain * 800.0 == pytest.approx(0.0)


@pytest.mark.parametrize("a, b, values, words", [
    (_point("piston_retracted", 500.0), _point("piston_extended", 520.0), (0.0, 0.1),
     "piston_retracted and piston_extended: span 20.0 counts"),
    (_point("knee_stop", 500.0, noise=20.0), _point("knee_angle", 200.0), (0.0, -0.7),
     "knee_stop: noise 20.00 counts"),
    (_point("knee_stop", 500.0), _point("knee_angle", 200.0), (0.0, 0.0),
     "reference values must differ"),
])
def test_impossible_points_are_refused_naming_the_step(a, b, values, words):
    with pytest.raises(rc.CalibrationRefused, match=words):
        rc.two_point(a, values[0], b, values[1], SETTINGS.min_span_counts,
                     SETTINGS.max_noise_fraction)


def test_a_saturated_count_is_refused_and_a_steady_one_measured():
    counts = np.full(100, 512)
    counts[::2] = 513
    point = rc.measure_point("ambient", counts, 10)
    assert point.mean_counts == pytest.approx(512.5) and point.noise_counts == pytest.approx(0.5)
    for end, words in ((0, "saturated \\(0 in 1 of 100"), (1023, "saturated \\(1023 in 1 of")):
        counts[7] = end
        with pytest.raises(rc.CalibrationRefused, match="ambient: counts " + words):
            rc.measure_point("ambient", counts, 10)


def test_typed_values_need_their_unit():
    assert parse_quantity("5 bar", PRESSURE_UNITS) == pytest.approx(5e5)
    assert parse_quantity("450000 Pa", PRESSURE_UNITS) == 450000.0
    assert parse_quantity("", PRESSURE_UNITS, default=101325.0) == 101325.0
    assert parse_quantity("-45deg", ANGLE_UNITS) == pytest.approx(-np.pi / 4)
    for text in ("5", "five bar", "5 psi", ""):
        with pytest.raises(ValueError):
            parse_quantity(text, PRESSURE_UNITS)


class ValveModel:
    """A closed-centre valve: no flow within +-overlap of the centre, else the chambers fill
    and vent at a rate growing with the opening, between ambient and supply (ADC counts)."""

    def __init__(self, centre, overlap, rate=2.0, supply=True, safe_at=()):
        self.centre, self.overlap, self.rate, self.supply = centre, overlap, rate, supply
        self.p = np.array([100.0, 100.0])
        self.rng = np.random.default_rng(3)
        self.safe_at, self.holds = safe_at, 0  # the holds (numbered from 1) that see it safe

    def hold(self, counts, samples):
        self.holds += 1
        opening = abs(counts - self.centre) - self.overlap
        out = np.empty((samples, 2))
        for k in range(samples):
            if opening > 0 and self.supply:
                sign = 1.0 if counts > self.centre else -1.0
                self.p += self.rate * opening * np.array([sign, -sign]) * 0.01
                self.p = np.clip(self.p, 100.0, 600.0)
            out[k] = self.p + self.rng.normal(0.0, 0.5, 2)
        safe = self.safe_at == "all" or self.holds in self.safe_at
        return out, safe


def _search(nominal=1980):
    return rc.valve_search(SETTINGS, 1000.0, nominal, 240000.0, (60, 3900))


@pytest.mark.parametrize("centre, overlap", [(2050.0, 40.9), (1980.5, 12.3), (1900.2, 60.0)])
def test_the_valve_search_finds_the_middle_of_the_no_flow_band(centre, overlap):
    found = rc.find_valve_centre(ValveModel(centre, overlap), _search())
    assert abs(found.centre_counts - centre) <= 1.0, found
    assert found.low_edge_counts < centre - overlap < centre + overlap < found.high_edge_counts


def test_the_valve_search_refuses_when_nothing_flows_or_the_band_is_outside():
    with pytest.raises(rc.CalibrationRefused, match="valve: no flow at .* is the supply on"):
        rc.find_valve_centre(ValveModel(2050.0, 40.0, supply=False), _search())
    with pytest.raises(rc.CalibrationRefused, match="no flow anywhere"):
        rc.find_valve_centre(ValveModel(2500.0, 40.0), _search())


def test_the_valve_search_starts_a_side_again_when_the_arduino_made_the_valve_safe():
    model = ValveModel(2050.0, 40.9, safe_at={40, 300})
    found = rc.find_valve_centre(model, _search())
    assert abs(found.centre_counts - 2050.0) <= 1.0 and model.holds > 300
    with pytest.raises(rc.CalibrationRefused, match="held the valve safe during 4 searches"):
        rc.find_valve_centre(ValveModel(2050.0, 40.9, safe_at="all"), _search())


def _leg(valve_offset=-830.0, valve_gain=240000.0):
    return LegResult({
        "chamber_1_pressure": {"offset_pa": -25000.0, "gain_pa_per_count": 1020.0},
        "chamber_2_pressure": {"offset_pa": 15000.0, "gain_pa_per_count": 950.0},
        "piston_position": {"offset_m": -0.006, "gain_m_per_count": 1.15e-4},
        "knee_angle": {"offset_rad": -1.35, "gain_rad_per_count": 0.0027},
        "valve": {"offset_counts": valve_offset, "gain_counts_per_a": valve_gain}},
        {"valve_centre_counts": 2050.0})


def test_the_file_is_a_parameters_file_whose_record_no_loader_refuses(tmp_path):
    text = calibration_document([_leg()], "/dev/ttyACM0", "/x/driver.yaml",
                                {"device": "/dev/ttyACM0", "board_identity": "unknown",
                                 "usb": "none"}, "2030-01-02T03:04:05+00:00")
    path = tmp_path / "rig.yaml"
    path.write_text(text)
    record = yaml.safe_load(text)["/**"]["ros__parameters"]["calibration_record"]
    assert record["date_utc"] == "2030-01-02T03:04:05+00:00"  # a string, not a date
    assert record["port"] == "/dev/ttyACM0" and record["legs"] == 1
    # The controllers' configuration (bringup's check) takes the file and ignores its extra sections.
    load_config(CONFIG_DIR, extra_files=[path])
    # As the driver node takes it: every driver.yaml key a parameter, the file's values
    # replacing theirs one by one (leg slot 1, not in the file, keeps driver.yaml's).
    section = cal.load_driver_sections(DRIVER_FILE)
    for dotted, value in cal.flatten(P.load_sections([path])["driver"]).items():
        P.apply_override(section, dotted.split(".", 1)[1], value)
    config = cal.driver_config_from_section(section, cal.driver_schema(CONFIG_DIR))
    assert config.calibration[0].knee_angle.gain == 0.0027
    assert config.calibration[0].valve.offset == -830.0
    assert config.calibration[1] == cal.load_driver_config(DRIVER_FILE).calibration[1]


def test_a_measured_valve_the_dac_cannot_serve_is_refused():
    base = cal.load_driver_sections(DRIVER_FILE)
    schema = cal.driver_schema(CONFIG_DIR)
    checked_config(base, [_leg(valve_offset=-1023.75, valve_gain=255937.5)], schema)
    with pytest.raises(Exception, match="not a valid driver configuration.*outside the 12-bit"):
        checked_config(base, [_leg(valve_offset=-1011.0, valve_gain=255937.5)], schema)


def test_the_emulator_takes_the_rig_actions_of_the_calibration(tmp_path):
    config = load_config(CONFIG_DIR)
    driver = cal.load_driver_config(DRIVER_FILE)
    emu = ArduinoEmulator(config, driver, n_legs=1)
    leg = driver.calibration[0]

    def counts_of(sensor, value):  # the inverse calibration, unrounded
        return (value - sensor.offset) / sensor.gain

    def mean_counts(periods=200):
        counts = []
        for _ in range(periods):
            emu.rig.advance_plant(0, None)
            counts.append(emu.rig.sample_counts(0))
        return np.mean(counts, axis=0)

    for command in ("supply off", "piston 0 retracted", "knee 0 -0.7", "gauge 0 2 450000"):
        assert emu.control(command) == "ok"
    p1, p2, x, knee = mean_counts()
    ambient = counts_of(leg.chamber_1_pressure, config.actuator.ambient_pressure_pa)
    assert abs(p1 - ambient) < 0.6
    assert abs(p2 - counts_of(leg.chamber_2_pressure, 450000.0)) < 0.6
    assert abs(x - 0.0) < 0.5  # retracted: 0 m (the default calibration's count 0)
    assert abs(knee - counts_of(leg.knee_angle, -0.7)) < 0.6
    for command in ("piston 0 extended", "knee 0 stop", "gauge 0 2 off"):
        assert emu.control(command) == "ok"
    p1, p2, x, knee = mean_counts()
    assert abs(p2 - ambient) < 0.6  # vented again: the supply is off
    assert abs(x - 1023) < 0.5 and abs(knee - counts_of(leg.knee_angle, 0.0)) < 0.6
    for command in ("supply on", "piston 0 free", "knee 0 free"):
        assert emu.control(command) == "ok"
    for bad in ("supply maybe", "piston 1 retracted", "knee 0 0.5", "gauge 0 3 1e5",
                "gauge 0 1 -5", "piston 0"):
        assert emu.control(bad).startswith(("bad command", "unknown command")), bad


def test_with_driver_yamls_calibration_the_emulators_one_adc_is_the_sims():
    """sim.yaml's ADC grid is driver.yaml's calibration: quantising once, through the
    calibration, gives the counts the sim's own quantisation gave."""
    from hipwalk_sim.core.simulated_leg import SimulatedLeg

    config = load_config(CONFIG_DIR)
    leg = cal.load_driver_config(DRIVER_FILE).calibration[0]
    quantised, analog = SimulatedLeg(config, 5), SimulatedLeg(config, 5)
    for _ in range(2000):
        x, knee, p1, p2 = quantised.sample()
        ax, aknee, ap1, ap2 = analog.sample_analog()
        assert leg.to_adc(p1, p2, x, knee, 10) == leg.to_adc(ap1, ap2, ax, aknee, 10)
