"""Metrics from the controllers' messages: knee contacts, sample alignment, time axes."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from hipwalk_bringup.core.leg_metrics import RunningRecord, RunRecord, knee_contact
from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR

PERIOD_NS = 1_000_000


def test_flicker_on_the_stop_is_one_contact_and_a_real_release_ends_it():
    stop, release = 0.0, 0.02
    resting = np.array([-0.003, 0.0, -0.003, 0.0, 0.003, -0.003, 0.0])  # ADC flicker on the stop
    swing = np.linspace(-0.05, -0.5, 5)                                    # knee flexes: released
    contact = knee_contact(np.concatenate([[-0.2], resting, swing, resting]), stop, release)
    onsets = np.flatnonzero(np.diff(np.concatenate([[0.0], contact])) > 0)
    assert onsets.size == 2
    assert contact[0] == 0.0 and contact[2] == 1.0 and contact[len(resting) + 2] == 0.0


def _messages(sequence: int, stamp_ns: int, error: float):
    header = SimpleNamespace(stamp=SimpleNamespace(sec=stamp_ns // 1_000_000_000,
                                                   nanosec=stamp_ns % 1_000_000_000))
    torque = SimpleNamespace(header=header, sequence=sequence, theta1_desired_rad=0.1,
                             theta1_error_rad=error, hip_torque_nm=1.0, s_radps=0.0,
                             theta2_rad=-0.3)
    force = SimpleNamespace(header=header, sequence=sequence, force_desired_n=5.0,
                            force_measured_n=4.0, s_n=0.0, valve_saturated=False)
    return torque, force


def test_arduino_runs_are_timed_from_the_first_stamp_not_from_its_sequence():
    # The Arduino's counter was at 70000 when the run started, and it reset (to 0) at
    # sample 1500; stamps stay one period apart throughout.
    record = RunRecord([""], PERIOD_NS * 1e-9, time_axis="stamp")
    t0_ns = 1_800_000_000_123_456
    for k in range(3000):
        if k == 700:
            continue  # one sample lost
        sequence = 70000 + k if k < 1500 else k - 1500
        torque, force = _messages(sequence, t0_ns + k * PERIOD_NS, error=0.01 if k >= 1000 else 1.0)
        record.on_torque("", torque)
        record.on_force("", force)
    series = record.series("", load_config(CONFIG_DIR))
    assert series["t"][0] == 0.0 and series["t"][-1] == pytest.approx(2.999)
    assert series["t"].size == 2999 and np.all(np.diff(series["t"]) > 0)
    metrics = record.leg_metrics("", load_config(CONFIG_DIR), settle_s=1.0)
    assert metrics["rms_error_rad"] == pytest.approx(0.01)
    assert metrics["samples"] == 2999


def test_sim_runs_are_timed_by_sequence_so_a_lost_first_message_shifts_nothing():
    record = RunRecord(["left", "right"], PERIOD_NS * 1e-9)
    for k in range(5, 2000):  # samples 0..4 never heard
        torque, force = _messages(k, 999_000_000_000 + 17 + k * PERIOD_NS, error=0.02)
        record.on_torque("left", torque)
        if k % 2:
            record.on_force("left", force)  # only paired samples count
    series = record.series("left", load_config(CONFIG_DIR))
    assert series["t"][0] == pytest.approx(0.005) and series["sequence"][0] == 5
    assert series["t"].size == 998  # the odd sequences 5..1999
    assert record.leg_metrics("right", load_config(CONFIG_DIR), 1.0) == {}
    table = record.metrics_table(load_config(CONFIG_DIR), 1.0)
    assert "| left | right |" in table and "n/a" in table


def test_an_unknown_time_axis_is_refused():
    with pytest.raises(ValueError, match="time_axis"):
        RunRecord([""], 1e-3, time_axis="wall")
    assert math.isfinite(RunRecord([""], 1e-3).period_s)


def _gait_messages(n: int, seed: int):
    """(torque, force) of n samples of a synthetic average-gait run, knee contacts included."""
    rng = np.random.default_rng(seed)
    config = load_config(CONFIG_DIR)
    for k in range(n):
        t = k * PERIOD_NS * 1e-9
        torque, force = _messages(k, k * PERIOD_NS, error=float(rng.normal(0.0, 0.01)))
        torque.theta1_desired_rad = -0.3 * math.sin(config.gait.omega_radps * t)
        torque.s_radps = 5.0 if k < 700 else float(rng.normal(0.0, 0.1))
        # The knee rests on its stop for a while every 0.5 s (with ADC flicker).
        on_stop = (k % 500) < 120
        torque.theta2_rad = (config.robot.knee_stop_angle_rad - (0.003 if k % 3 else 0.0)
                             if on_stop else -0.4)
        force.force_measured_n = 5.0 + float(rng.normal(0.0, 1.0))
        yield torque, force


def test_the_running_record_gives_the_record_of_every_sample_in_bounded_memory():
    config = load_config(CONFIG_DIR)
    full = RunRecord([""], config.control.period_s)
    running = RunningRecord([""], config, 1.0, block_s=0.5)
    rng = np.random.default_rng(7)
    held = []
    for k, (torque, force) in enumerate(_gait_messages(6000, 7)):
        full.on_torque("", torque)
        full.on_force("", force)
        if k % 97 == 0:
            continue                      # a sample the listener never heard
        running.on_torque("", torque)
        held.append(force)
        if rng.random() < 0.5 or len(held) > 20:  # force messages come late and out of order
            rng.shuffle(held)
            for message in held:
                running.on_force("", message)
            held.clear()
        assert running.pending_samples("") <= 2 * 500 + 21
    for message in held:
        running.on_force("", message)
    for k in range(0, 6000, 97):           # what the listener missed never enters the full one
        del full.legs[""].torque[k]
    expected = full.leg_metrics("", config, settle_s=1.0)
    got = running.leg_metrics("")
    # 12 rests on the stop (the first sample heard reads below the stop, so the first counts).
    assert expected["knee_impacts"] == 12 and got["samples"] == expected["samples"]
    assert running.late("") == 0
    for name, value in expected.items():
        assert (math.isnan(value) and math.isnan(got[name])) or got[name] == value, name
    assert "Tracking metrics" in running.metrics_table()


def test_a_message_over_a_block_late_is_counted_and_left_out():
    config = load_config(CONFIG_DIR)
    running = RunningRecord([""], config, 0.0, block_s=0.1)
    messages = list(_gait_messages(1000, 3))
    for torque, force in messages[1:]:
        running.on_torque("", torque)
        running.on_force("", force)
    running.on_force("", messages[0][1])   # sample 0, 999 samples late
    assert running.late("") == 1
    assert running.leg_metrics("")["samples"] == 999
    assert "t = 1.0 s" in running.progress(0.0)


@pytest.mark.parametrize("duration_s, last", [(2.0, 1999), (0.0015, 1), (0.001, 0), (10.0, 9999)])
def test_the_last_sample_of_a_run_is_the_sims_last(duration_s, last):
    # The sim stops once k periods cover the duration: k = ceil(duration / period) samples.
    assert RunningRecord([""], load_config(CONFIG_DIR), 0.0).last_index(duration_s) == last


def test_the_end_of_a_run_is_heard_only_when_both_topics_of_every_leg_reached_it():
    running = RunningRecord(["left", "right"], load_config(CONFIG_DIR), 0.0)
    messages = list(_gait_messages(10, 5))
    for leg in ("left", "right"):
        for torque, force in messages[:-1]:
            running.on_torque(leg, torque)
            running.on_force(leg, force)
    assert not running.heard_through(9)
    running.on_torque("left", messages[-1][0])
    running.on_force("left", messages[-1][1])
    running.on_torque("right", messages[-1][0])
    assert not running.heard_through(9)   # the right leg's last force is still missing
    running.on_force("right", messages[-1][1])
    assert running.heard_through(9) and running.heard_through(8) and not running.heard_through(10)


def test_a_ramped_down_gait_is_at_rest_once_every_leg_asked_for_zero_long_enough():
    running = RunningRecord(["left", "right"], load_config(CONFIG_DIR), 0.0)

    def hear(leg: str, sequence: int, theta1d_rad: float) -> None:
        torque, _ = _messages(sequence, sequence * PERIOD_NS, 0.0)
        torque.theta1_desired_rad = theta1d_rad
        running.on_torque(leg, torque)

    for k in range(100):  # the ramp's end: theta1d reaches exactly 0 at sample 60
        hear("left", k, max(0.0, 0.3 * (60 - k) / 60))
    for k in range(95):
        hear("right", k, max(0.0, 0.3 * (60 - k) / 60))
    assert running.gait_at_rest(39) is False   # right: heard to 94, 35 samples after its last 59
    hear("right", 99, 0.0)
    assert running.gait_at_rest(40) and not running.gait_at_rest(41)
    hear("left", 97, 0.01)  # a late message of a moving gait: not at rest any more
    assert not running.gait_at_rest(39)
