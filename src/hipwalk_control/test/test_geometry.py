"""Lever geometry (Fig 7, eq 29): analytic facts, round trips, errors."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hipwalk_control.core import geometry as geo
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import ConfigError, kernel_params, replace
from source_tree import CONFIG_DIR


@pytest.fixture(scope="module")
def actuator():
    return load_config(CONFIG_DIR).actuator


@pytest.fixture(scope="module")
def act(actuator):
    return kernel_params(actuator)


def _branch_grid(act, margin=1e-3, n=301):
    """theta1 over the working branch, away from its dead points."""
    gamma = act.lever_angle_rad
    sigma = 1.0 if math.sin(gamma) >= 0.0 else -1.0
    lo, hi = (gamma - math.pi, gamma) if sigma > 0 else (gamma, gamma + math.pi)
    return np.linspace(lo + margin, hi - margin, n)


def _fig7_torque(force_n, theta1, a, b, gamma):
    """Hip torque from the Fig 7 vectors, by cross product (independent of the module)."""
    lever_tip = a * np.array([math.sin(gamma), -math.cos(gamma)])
    attach = b * np.array([math.sin(theta1), -math.cos(theta1)])
    along = attach - lever_tip
    f_vec = force_n * along / np.linalg.norm(along)  # extension pushes the attachment away
    return attach[0] * f_vec[1] - attach[1] * f_vec[0], float(np.linalg.norm(along))


def test_law_of_cosines_against_vectors(act):
    for theta1 in np.linspace(-1.2, 1.2, 25):
        _, c_vec = _fig7_torque(1.0, theta1, act.lever_length_m, act.leg_attach_m,
                                act.lever_angle_rad)
        assert geo.cylinder_length(theta1, act) == pytest.approx(c_vec, rel=1e-12)
        assert geo.piston_position(theta1, act) == pytest.approx(
            c_vec - act.cylinder_retracted_m, abs=1e-12)


@pytest.mark.parametrize("gamma", [math.pi / 2, 1.2, -math.pi / 2])
def test_torque_sign_and_size_match_cross_product(actuator, gamma):
    kp = kernel_params(replace(actuator, lever_angle_rad=gamma))
    for theta1 in np.linspace(-0.6, 0.6, 13):
        for force in (-40.0, 7.0, 55.0):
            tau_vec, _ = _fig7_torque(force, theta1, kp.lever_length_m, kp.leg_attach_m, gamma)
            assert geo.torque_from_force(force, theta1, kp) == pytest.approx(tau_vec, rel=1e-10,
                                                                             abs=1e-12)


def test_extension_pushes_leg_back_with_default_lever(act):
    # gamma = pi/2: lever points forward, so pushing the cylinder out swings the leg back.
    assert geo.moment_arm(0.0, act) > 0.0
    assert geo.torque_from_force(10.0, 0.0, act) < 0.0


def test_virtual_work_power_balance(act):
    # F x' = tau theta1' for any F and theta1' (energy consistency of tau <-> F and x').
    for theta1 in _branch_grid(act, margin=0.05, n=41):
        for dtheta1 in (-2.0, 0.3):
            force = 23.0
            power_cyl = force * geo.piston_velocity(theta1, dtheta1, act)
            power_hip = geo.torque_from_force(force, theta1, act) * dtheta1
            assert power_cyl == pytest.approx(power_hip, rel=1e-12, abs=1e-15)


def test_theta_x_theta_round_trip_over_branch(act):
    for theta1 in _branch_grid(act):
        x = geo.piston_position(theta1, act)
        assert geo.theta1_from_piston(x, act) == pytest.approx(theta1, abs=1e-9)


@pytest.mark.parametrize("gamma", [1.2, -math.pi / 2])
def test_round_trip_other_lever_angles(actuator, gamma):
    kp = kernel_params(replace(actuator, lever_angle_rad=gamma))
    for theta1 in _branch_grid(kp, margin=1e-2, n=101):
        x = geo.piston_position(theta1, kp)
        back = geo.theta1_from_piston(x, kp)
        assert math.sin(back - theta1) == pytest.approx(0.0, abs=1e-9)
        assert math.cos(back - theta1) > 0.0


def test_x_theta_x_round_trip_over_stroke(act):
    for x in np.linspace(0.0, act.stroke_m, 101):
        theta1 = geo.theta1_from_piston(x, act)
        assert geo.piston_position(theta1, act) == pytest.approx(x, abs=1e-12)


def test_stroke_end_angles(act):
    # Hand computation, a = 0.10, b = 0.15, gamma = pi/2: sin(theta1) = (a^2 + b^2 - c^2)/(2ab).
    a, b = act.lever_length_m, act.leg_attach_m
    for x in (0.0, act.stroke_m):
        c = x + act.cylinder_retracted_m
        expected = math.asin((a * a + b * b - c * c) / (2 * a * b))
        assert geo.theta1_from_piston(x, act) == pytest.approx(expected, abs=1e-12)
    assert geo.theta1_from_piston(0.0, act) == pytest.approx(0.546851, abs=1e-6)


def test_tau_force_round_trips(act):
    for theta1 in _branch_grid(act, margin=0.05, n=61):
        for tau in (-2.0, -0.1, 0.5, 1.7):
            force = geo.force_from_torque(tau, theta1, act)
            assert geo.torque_from_force(force, theta1, act) == pytest.approx(tau, rel=1e-12)
            # eq 29 magnitude: |F| = |tau| c / (a b |sin(gamma - theta1)|)
            c = geo.cylinder_length(theta1, act)
            mag = abs(tau) * c / (act.lever_length_m * act.leg_attach_m
                                  * abs(math.sin(act.lever_angle_rad - theta1)))
            assert abs(force) == pytest.approx(mag, rel=1e-12)


def test_vanishing_moment_arm_raises(act):
    dead = act.lever_angle_rad  # sin(gamma - theta1) = 0
    assert abs(geo.moment_arm(dead, act)) < 1e-12
    with pytest.raises(ValueError, match="moment arm"):
        geo.force_from_torque(1.0, dead, act)
    with pytest.raises(ValueError, match="moment arm"):
        geo.force_from_torque(1.0, dead - math.pi, act)
    with pytest.raises(ValueError, match="moment arm"):
        geo.force_rate_from_torque(1.0, 0.0, dead, 0.0, act)


def test_inverse_outside_geometry_raises(act):
    a, b, c0 = act.lever_length_m, act.leg_attach_m, act.cylinder_retracted_m
    for c in (a + b, a + b + 0.01, abs(a - b), abs(a - b) - 0.01):
        with pytest.raises(ValueError, match="lever"):
            geo.theta1_from_piston(c - c0, act)


def test_piston_velocity_matches_finite_difference(act):
    h = 1e-6
    for theta1 in _branch_grid(act, margin=0.05, n=31):
        fd = (geo.piston_position(theta1 + h, act) - geo.piston_position(theta1 - h, act)) / (2 * h)
        assert geo.piston_velocity(theta1, 1.0, act) == pytest.approx(fd, rel=1e-7, abs=1e-10)
        assert geo.piston_velocity(theta1, -3.0, act) == pytest.approx(-3.0 * fd, rel=1e-7,
                                                                       abs=1e-10)


def test_arm_derivative_and_force_rate_match_finite_difference(act):
    h = 1e-6
    for theta1 in _branch_grid(act, margin=0.1, n=21):
        fd = (geo.moment_arm(theta1 + h, act) - geo.moment_arm(theta1 - h, act)) / (2 * h)
        assert geo.moment_arm_derivative(theta1, act) == pytest.approx(fd, rel=1e-6, abs=1e-9)
    # F(t) = -tau(t)/r(theta1(t)) along a smooth trajectory.
    dt = 1e-6

    def force_at(t):
        return geo.force_from_torque(1.2 * math.sin(3 * t), 0.3 * math.sin(2 * t), act)

    for t in (0.1, 0.7, 1.3):
        fd = (force_at(t + dt) - force_at(t - dt)) / (2 * dt)
        rate = geo.force_rate_from_torque(1.2 * math.sin(3 * t), 3.6 * math.cos(3 * t),
                                          0.3 * math.sin(2 * t), 0.6 * math.cos(2 * t), act)
        assert rate == pytest.approx(fd, rel=1e-6)


def test_check_working_range_accepts_gait_range(actuator):
    x_min, x_max, arm_min = geo.check_working_range(actuator, -0.3, 0.3)
    assert 0.0 < x_min < x_max < actuator.stroke_m
    assert x_min == pytest.approx(0.0237348, abs=1e-6)   # c(0.3) - 0.13 by hand
    assert arm_min == pytest.approx(0.0704576, abs=1e-6)  # arm at theta1 = -0.3


def test_check_working_range_rejects_dead_point(actuator):
    with pytest.raises(ConfigError, match="moment arm vanishes"):
        geo.check_working_range(actuator, 1.0, 1.7)   # gamma = pi/2 inside


def test_check_working_range_rejects_stroke_and_branch(actuator):
    with pytest.raises(ConfigError, match="outside"):
        geo.check_working_range(actuator, -0.3, 0.6)    # x < 0 beyond 0.547 rad
    with pytest.raises(ConfigError, match="outside"):
        geo.check_working_range(replace(actuator, cylinder_retracted_m=0.16), -0.3, 0.3)
    with pytest.raises(ConfigError, match="working branch"):
        geo.check_working_range(actuator, 1.7, 2.0)     # the mirror branch
    with pytest.raises(ConfigError, match="invalid"):
        geo.check_working_range(actuator, 0.3, -0.3)
