"""The valve gate (watchdog, NaN refusal, clamping, e-stop), sensor-loss detection, the
usable sensor samples and the expected publishers, without ROS."""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from hipwalk_control.core import safety
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import kernel_params
from source_tree import CONFIG_DIR


def _gate() -> safety.ValveGate:
    return safety.ValveGate("hip", watchdog_s=0.05, period_s=0.001)


def test_watchdog_trips_after_more_than_its_time_on_the_sim_clock_and_commands_bring_it_back():
    gate = _gate()
    assert gate.output(0) is None and gate.reason == safety.IDLE
    assert gate.command(0, 0.013, True)
    outputs = {k: gate.output(k) for k in range(0, 60)}
    assert all(outputs[k] == 0.013 for k in range(51))  # 50 ms old is still fresh
    assert all(outputs[k] is None for k in range(51, 60)) and gate.reason == safety.WATCHDOG
    trip = [e for e in gate.events if e["reason"] == safety.WATCHDOG]
    assert len(trip) == 1 and trip[0]["k"] == 51 and math.isclose(trip[0]["elapsed_ms"], 51.0)
    assert gate.counts["watchdog_trips"] == 1
    gate.command(60, 0.011, True)
    assert gate.output(60) == 0.011 and gate.events[-1]["event"] == "active"


def test_non_finite_commands_are_refused_and_held_safe_until_a_valid_one():
    gate = _gate()
    gate.command(0, 0.013, True)
    gate.output(0)
    for value in (math.nan, math.inf, -math.inf):
        assert not gate.command(1, value, True)
        assert gate.output(1) is None and gate.reason == safety.NON_FINITE
    assert gate.counts["non_finite"] == 3
    assert gate.command(2, 0.012, True) and gate.output(2) == 0.012
    assert not gate.command(3, 0.012, False) or gate.output(3) is None  # disabled: safe
    assert gate.reason == safety.DISABLED


def test_estop_latches_until_reset_and_reset_waits_for_a_new_command():
    gate = _gate()
    gate.command(0, 0.013, True)
    gate.output(0)
    gate.estop(1)
    for k in range(1, 10):
        gate.command(k, 0.013, True)
        assert gate.output(k) is None and gate.reason == safety.ESTOP
    gate.reset(10)
    assert gate.output(10) is None and gate.reason == safety.IDLE
    gate.command(11, 0.014, True)
    assert gate.output(11) == 0.014
    assert [e["event"] for e in gate.events] == ["active", "safe", "reason", "active"]


def test_sensor_watch_reports_each_loss_and_return_once():
    watch = safety.SensorWatch(timeout_s=0.1)
    assert not watch.check(5.0)  # nothing received yet: nothing lost
    watch.fresh(0.0)
    assert not watch.check(0.1)
    assert watch.check(0.11) and not watch.check(0.5)
    assert watch.fresh(0.6) and not watch.fresh(0.601)
    assert watch.losses == 1


def test_non_finite_names_the_field():
    class Sample:
        chamber_1_pressure_pa = 3e5
        chamber_2_pressure_pa = math.nan
        piston_position_m = 0.05
        knee_angle_rad = 0.0
    assert safety.non_finite_sample(Sample()) == "chamber_2_pressure_pa = nan"
    Sample.chamber_2_pressure_pa = 3e5
    assert safety.non_finite_sample(Sample()) is None


# --- what a controller can use of a sample ------------------------------------------

CONFIG = load_config(CONFIG_DIR)
LIMITS = safety.sample_limits(CONFIG)


def _sample(**changes: float) -> SimpleNamespace:
    values = {"chamber_1_pressure_pa": 3.0e5, "chamber_2_pressure_pa": 3.0e5,
              "piston_position_m": 0.05, "knee_angle_rad": 0.0}
    return SimpleNamespace(**{**values, **changes})


def test_a_sample_inside_every_sensor_range_is_usable_up_to_one_count_beyond_its_ends():
    stroke = CONFIG.actuator.stroke_m
    count = CONFIG.sensors.position_range_m / ((1 << CONFIG.sensors.adc_bits) - 1)
    half_knee = CONFIG.sensors.knee_range_rad / 2
    for changes in ({}, {"piston_position_m": 0.0}, {"piston_position_m": stroke},
                    {"piston_position_m": -count}, {"piston_position_m": stroke + count},
                    {"knee_angle_rad": -half_knee}, {"knee_angle_rad": half_knee},
                    {"chamber_1_pressure_pa": CONFIG.sensors.pressure_max_pa},
                    {"chamber_2_pressure_pa": 1.0}):
        assert safety.unusable_sample(_sample(**changes), LIMITS) is None, changes


@pytest.mark.parametrize("field, value, words", [
    # What a driver bug or a foreign publisher sent (the controllers ended on it).
    ("piston_position_m", 6.4, "piston_position_m = 6.4 m, outside [-9.775e-05, 0.1001] m"),
    ("chamber_1_pressure_pa", 64e6, "chamber_1_pressure_pa = 64000000.0 Pa, outside [0, "),
    ("chamber_2_pressure_pa", -1.0, "chamber_2_pressure_pa = -1.0 Pa, not a positive"),
    ("chamber_2_pressure_pa", 0.0, "chamber_2_pressure_pa = 0.0 Pa, not a positive"),
    ("knee_angle_rad", 190.0, "knee_angle_rad = 190.0 rad, outside [-1.503, 1.503] rad"),
    ("piston_position_m", -0.001, "piston_position_m = -0.001 m, outside"),
    ("piston_position_m", 0.1002, "piston_position_m = 0.1002 m, outside"),
    ("knee_angle_rad", math.nan, "knee_angle_rad = nan, not finite"),
    ("chamber_1_pressure_pa", math.inf, "chamber_1_pressure_pa = inf, not finite"),
])
def test_an_unusable_sample_is_named_by_its_field_and_value(field, value, words):
    assert safety.unusable_sample(_sample(**{field: value}), LIMITS).startswith(words)


def test_the_first_unusable_field_is_named_and_non_finite_goes_first():
    absurd = _sample(chamber_1_pressure_pa=64e6, chamber_2_pressure_pa=64e6,
                     piston_position_m=6.4, knee_angle_rad=190.0)
    assert safety.unusable_sample(absurd, LIMITS).startswith("chamber_1_pressure_pa = 64000000.0")
    absurd.knee_angle_rad = math.nan
    assert safety.unusable_sample(absurd, LIMITS).startswith("chamber_1_pressure_pa")
    assert safety.unusable_sample(_sample(chamber_2_pressure_pa=math.nan, piston_position_m=6.4),
                                  LIMITS) == "chamber_2_pressure_pa = nan, not finite"


def test_the_sensor_ranges_come_from_the_configuration():
    config = load_config(CONFIG_DIR, overrides={"sensors.pressure_max_pa": 2.0e6,
                                    "sensors.knee_range_rad": 6.0})
    limits = safety.sample_limits(config)
    assert safety.unusable_sample(_sample(chamber_1_pressure_pa=1.5e6, knee_angle_rad=2.9),
                                  limits) is None
    assert safety.unusable_sample(_sample(chamber_1_pressure_pa=1.5e6), LIMITS) is not None
    assert safety.unusable_sample(_sample(knee_angle_rad=2.9), LIMITS) is not None


def test_a_stroke_beyond_the_lever_geometry_narrows_the_usable_piston_range():
    from hipwalk_control.core.geometry import theta1_from_piston

    # a + b - c0 = 0.12 m: a stroke of 0.2 m reaches past the lever's dead point,
    # where the geometry has no inverse (the law would raise).
    config = load_config(CONFIG_DIR, overrides={"actuator.stroke_m": 0.2})
    limits = safety.sample_limits(config)
    low, high = limits.ranges["piston_position_m"]
    act = kernel_params(config.actuator)
    theta1_from_piston(high, act)  # usable up to here
    assert 0.119 < high < 0.12
    assert safety.unusable_sample(_sample(piston_position_m=0.15), limits).startswith(
        "piston_position_m = 0.15 m, outside")
    assert safety.unusable_sample(_sample(piston_position_m=0.11), limits) is None
    assert low == LIMITS.ranges["piston_position_m"][0]


# --- the valve's current range, and who may command it ------------------------------

def test_a_current_outside_the_valve_range_is_clamped_and_nan_refused():
    assert safety.limit_current(0.013, 0.004, 0.020) == (0.013, "")
    assert safety.limit_current(1.0e6, 0.004, 0.020) == (0.020, safety.CLAMPED)
    assert safety.limit_current(-5.0, 0.004, 0.020) == (0.004, safety.CLAMPED)
    for value in (math.nan, math.inf, -math.inf):
        assert safety.limit_current(value, 0.004, 0.020) == (None, safety.NON_FINITE)


def test_the_gate_applies_a_clamped_current_and_counts_it():
    gate = safety.ValveGate("hip", watchdog_s=0.05, period_s=0.001, current_min_a=0.004,
                            current_max_a=0.020)
    assert gate.command(0, 1.0e6, True) and gate.clamped
    assert gate.output(0) == 0.020 and gate.reason == safety.COMMANDED
    assert gate.command(1, -5.0, True) and gate.output(1) == 0.004
    assert gate.command(2, 0.013, True) and not gate.clamped and gate.output(2) == 0.013
    assert gate.counts["clamped"] == 2
    assert [e["event"] for e in gate.events] == ["active"]  # applied: no transition


def test_a_refused_command_holds_the_valve_safe_until_one_is_taken():
    gate = _gate()
    gate.command(0, 0.013, True)
    gate.output(0)
    gate.refuse()
    assert gate.output(1) is None and gate.reason == safety.FOREIGN
    assert gate.counts["foreign_refused"] == 1
    assert gate.command(2, 0.013, True) and gate.output(2) == 0.013
    assert [(e["event"], e["reason"]) for e in gate.events] == [
        ("active", "commanded"), ("safe", safety.FOREIGN), ("active", "commanded")]


def test_only_the_legs_force_controller_is_an_expected_publisher():
    expected = "/left/force_controller"
    assert safety.unexpected_writers([expected], expected) == []
    assert safety.unexpected_writers([expected, "/intruder"], expected) == ["/intruder"]
    # A controller restarted while the killed one is still in the graph: both expected.
    assert safety.unexpected_writers([expected, expected], expected) == []
    assert safety.unexpected_writers(["/force_controller", expected], expected) == \
        ["/force_controller"]  # another leg's
    # Without it, one publisher alone commands the leg (a test, a tool); two are unexpected.
    assert safety.unexpected_writers(["/probe"], expected) == []
    assert safety.unexpected_writers(["/probe", "/intruder"], expected) == ["/intruder", "/probe"]
    assert safety.unexpected_writers([], expected) == []


def test_the_valve_warnings_name_the_count_the_range_and_the_publishers():
    assert safety.command_warnings(0, 0.004, 0.02, [], False) == []
    clamped, = safety.command_warnings(7, 0.004, 0.02, [], False)
    assert clamped.startswith("7 command(s) outside 0.004 .. 0.02 A clamped")
    foreign, = safety.command_warnings(0, 0.004, 0.02, ["/intruder"], True)
    assert "/intruder" in foreign and "refused" in foreign
    assert "applied" in safety.command_warnings(0, 0.004, 0.02, ["/intruder"], False)[0]


def test_start_watch_says_within_a_second_what_it_has_seen_until_started():
    from hipwalk_control.core.safety import StartWatch

    watch = StartWatch(("sensor samples", "hip torques"), start_s=10.0)
    assert watch.report(10.5) is None  # not due yet
    assert watch.report(10.75) == ("still waiting after 0.8 s: received no sensor samples, "
                                   "no hip torques")
    watch.received("sensor samples", 7)
    assert watch.report(11.5) is None  # one line a second at most
    watch.received("hip torques", 6)
    watch.received("hip torques", 8)
    assert watch.report(11.75) == ("still waiting after 1.8 s: received 1 sensor samples "
                                   "(newest for sample 7), 2 hip torques (newest for sample 8), "
                                   "none paired")
    watch.started = True
    assert watch.report(20.0) is None


def test_start_watch_of_one_input_names_only_that_one():
    from hipwalk_control.core.safety import StartWatch

    watch = StartWatch(("sensor samples",), start_s=0.0)
    watch.received("sensor samples", 3)
    assert watch.report(1.0) == "still waiting after 1.0 s: received 1 sensor samples (newest for sample 3)"
