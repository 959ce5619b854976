"""The valve gate (watchdog, NaN refusal, e-stop) and sensor-loss detection, without ROS."""
from __future__ import annotations

import math

from hipwalk_control import safety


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
