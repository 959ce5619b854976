"""Hybrid (knee-stop-aware) trajectory SMC: stop evidence, detection, locked model, momentum,
transition, and never worse than the paper's law.

Independent references: Table 1 for the rigid leg; a separate RK4
integration of the two-link leg with a stiff knee stop for the momentum
fact; the paper's law for the free-knee branch (and for every sample before
a stop is confirmed); a quantised, noisy sensor written out here for the
detection.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from hipwalk_control.core import leg_dynamics as ld
from hipwalk_control.core import params as P
from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR
from hipwalk_control.core.cascade import (TRAJECTORY_STATE_SIZE, GaitArgs, SensorSample,
                                          TrajectoryParams, new_trajectory_state, trajectory_step)
from hipwalk_control.core.estimator import ESTIMATOR_STATE_SIZE
from hipwalk_control.core.kernel import rk4_integrator
from hipwalk_control.core.hybrid_smc import (_BIAS_FREE, _BIAS_LOCKED, HYBRID_CONTROLLER,
                                             HYBRID_STATE_SIZE, PAPER_CONTROLLER, hybrid_smc,
                                             impact_weight, knee_on_stop, knee_stop_evidence,
                                             locked_knee_model, locked_rate)
from hipwalk_control.core.trajectory_smc import trajectory_smc_law


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG_DIR, overrides={"trajectory.controller": "hybrid"})


@pytest.fixture(scope="module")
def gk(cfg):
    return P.kernel_params(cfg.trajectory)


@pytest.fixture(scope="module")
def rk(cfg):
    return P.kernel_params(cfg.robot)


DT_S = 1e-3


def knee_count_rad(cfg) -> float:
    return cfg.sensors.knee_range_rad / (2 ** cfg.sensors.adc_bits - 1)


def arrive_and_rest(gk, rk, state, stop_rad: float, rest_s: float = 0.05) -> bool:
    """Feed the stop evidence a knee that extends onto ``stop_rad`` at 1 rad/s and rests
    there for ``rest_s``; whether the stop is confirmed at the end."""
    confirmed = False
    for k in range(30, 0, -1):
        confirmed = knee_stop_evidence(stop_rad - k * DT_S, 1.0, DT_S, gk, rk, state)[1]
    for _ in range(round(rest_s / DT_S)):
        confirmed = knee_stop_evidence(stop_rad, 0.0, DT_S, gk, rk, state)[1]
    return confirmed


def confirmed_state(gk, rk, stop_rad: float = 0.0):
    """A hybrid state that has seen the knee arrive at ``stop_rad`` and rest (off it now)."""
    state = np.zeros(HYBRID_STATE_SIZE)
    assert arrive_and_rest(gk, rk, state, stop_rad)
    state[0] = 0.0  # the on-stop flag: the tests set the knee where they want it
    return state


# --- configuration ------------------------------------------------------------

def test_controller_parameter_is_encoded_and_validated():
    assert P.kernel_params(load_config(CONFIG_DIR).trajectory).controller_id == PAPER_CONTROLLER
    hybrid = load_config(CONFIG_DIR, overrides={"trajectory.controller": "hybrid"})
    assert P.kernel_params(hybrid.trajectory).controller_id == HYBRID_CONTROLLER
    with pytest.raises(P.ConfigError, match="unknown trajectory controller 'smart'"):
        load_config(CONFIG_DIR, overrides={"trajectory.controller": "smart"})
    with pytest.raises(P.ConfigError, match="knee_lock_exit_rad must exceed"):
        load_config(CONFIG_DIR, overrides={"trajectory.knee_lock_exit_rad": 0.001})


def test_default_is_the_papers_controller():
    assert load_config(CONFIG_DIR).trajectory.controller == "paper"


def test_detection_thresholds_are_wider_than_the_sensors_flicker(cfg):
    # Enter within a few counts of the stop, leave only after several more:
    # the gap between them exceeds one count plus 3 sigma of noise on each side.
    count = knee_count_rad(cfg)
    gains = cfg.trajectory
    assert count <= gains.knee_lock_enter_rad <= 3 * count
    assert gains.knee_lock_exit_rad - gains.knee_lock_enter_rad > count + 6 * cfg.sensors.knee_noise_rad


# --- where the stop is, and whether there is one ----------------------------------

def test_a_knee_resting_from_the_start_does_not_confirm_a_stop(cfg, gk, rk):
    # A straight knee at rest is what a leg without a stop shows too before it moves.
    state = np.zeros(HYBRID_STATE_SIZE)
    stop = cfg.robot.knee_stop_angle_rad
    for _ in range(2000):
        assert knee_stop_evidence(stop, 0.0, DT_S, gk, rk, state) == (stop, False)


def test_arriving_and_resting_confirms_the_stop(cfg, gk, rk):
    g = cfg.trajectory
    stop = cfg.robot.knee_stop_angle_rad
    state = np.zeros(HYBRID_STATE_SIZE)
    assert not arrive_and_rest(gk, rk, state, stop, rest_s=g.knee_rest_s - 2 * DT_S)
    assert arrive_and_rest(gk, rk, np.zeros(HYBRID_STATE_SIZE), stop, rest_s=g.knee_rest_s + DT_S)
    # Passing through the stop's angle without resting (a free knee) confirms nothing.
    state = np.zeros(HYBRID_STATE_SIZE)
    for k in range(-60, 60):
        assert not knee_stop_evidence(stop + k * 2e-3, 2.0, DT_S, gk, rk, state)[1]
    # Nor does a knee that swings beyond L (which follows it slowly) and turns there:
    # it is beyond the limit, not resting at it.
    state = np.zeros(HYBRID_STATE_SIZE)
    for k in range(50):  # extending at 1 rad/s to 0.05 rad beyond the calibrated stop
        knee_stop_evidence(stop + k * 1e-3, 1.0, DT_S, gk, rk, state)
    for _ in range(30):  # and turning there
        assert not knee_stop_evidence(stop + 0.05, 0.0, DT_S, gk, rk, state)[1]


def test_a_knee_far_beyond_the_calibrated_stop_means_no_stop(cfg, gk, rk):
    g = cfg.trajectory
    stop = cfg.robot.knee_stop_angle_rad
    state = confirmed_state(gk, rk, stop)
    # The knee hyperextends to 0.3 rad and back: L follows at rise rate, past the bound.
    path = np.concatenate([np.linspace(stop, 0.3, 300), np.linspace(0.3, stop, 300)])
    answers = [knee_stop_evidence(th2, 0.0, DT_S, gk, rk, state) for th2 in path]
    limits = np.array([a[0] for a in answers])
    assert np.all(np.diff(limits[:300]) <= g.knee_limit_rise_radps * DT_S + 1e-15)
    crossed = int(np.argmax(limits > stop + g.knee_stop_absent_rad))
    assert crossed > 0 and not any(a[1] for a in answers[crossed:])
    # Back at the calibrated angle and resting: still no stop (L is far beyond it).
    assert not arrive_and_rest(gk, rk, state, stop)


def test_the_limit_finds_a_stop_off_its_calibration(cfg, gk, rk):
    g = cfg.trajectory
    calibrated = cfg.robot.knee_stop_angle_rad
    for offset_rad in (-0.02, 0.02):
        true_stop = calibrated + offset_rad
        state = np.zeros(HYBRID_STATE_SIZE)
        # The knee swings up onto the true stop once a second and rests there 0.4 s.
        confirmed_at = None
        for stride in range(5):
            for _ in range(600):  # free, flexed
                knee_stop_evidence(true_stop - 0.2, 0.0, DT_S, gk, rk, state)
            if arrive_and_rest(gk, rk, state, true_stop, rest_s=0.4) and confirmed_at is None:
                confirmed_at = stride
        assert confirmed_at is not None and confirmed_at <= 1, offset_rad
        assert state[2] == pytest.approx(true_stop, abs=1e-3)  # L, rad
    # An impact's overshoot (0.02 rad for 3 ms) moves L by at most rise x 3 ms.
    state = confirmed_state(gk, rk, calibrated)
    before = state[2]
    for _ in range(3):
        knee_stop_evidence(calibrated + 0.02, 0.0, DT_S, gk, rk, state)
    assert state[2] - before <= 3 * DT_S * g.knee_limit_rise_radps + 1e-15


def test_before_the_stop_is_confirmed_the_law_is_the_papers(cfg, gk, rk):
    # The knee on the calibrated stop, at rest since the start: locked if the
    # angle were trusted, but no stop is confirmed yet, so every term is the paper's.
    state = np.zeros(HYBRID_STATE_SIZE)
    rng = np.random.default_rng(5)
    stop = cfg.robot.knee_stop_angle_rad
    for _ in range(50):
        th1d, dth1d, ddth1d = rng.uniform(-0.3, 0.3), rng.uniform(-2, 2), rng.uniform(-10, 10)
        th1, dth1 = th1d + rng.uniform(-0.05, 0.05), dth1d + rng.uniform(-2, 2)  # also outside the layer
        hybrid = hybrid_smc(th1d, dth1d, ddth1d, th1, dth1, stop, 0.0, DT_S, gk, rk, state)
        paper = trajectory_smc_law(th1d, dth1d, ddth1d, th1, dth1, stop, 0.0, gk, rk)
        assert hybrid == pytest.approx(paper, rel=1e-12, abs=1e-12)


# --- detection -----------------------------------------------------------------

def test_detection_has_hysteresis(cfg, gk, rk):
    g = cfg.trajectory
    stop = cfg.robot.knee_stop_angle_rad
    enter, leave = g.knee_lock_enter_rad, g.knee_lock_exit_rad
    sequence = [  # (theta2, expected on-stop)
        (stop - 0.1, False),
        (stop - 0.5 * (enter + leave), False),   # between the thresholds, from off: stays off
        (stop - 0.5 * enter, True),              # within the enter band: on
        (stop + 0.002, True),                    # penetrating the stop
        (stop - 0.5 * (enter + leave), True),    # between the thresholds, from on: stays on
        (stop - 0.99 * leave, True),
        (stop - 1.01 * leave, False),            # beyond the exit band: off
        (stop - 0.5 * (enter + leave), False),
        (stop - 0.9 * enter, True),
    ]
    on = False
    for theta2, expected in sequence:
        on = knee_on_stop(on, theta2, 0.0, gk, stop)
        assert on is expected, (theta2, expected)


def test_a_knee_flexing_away_fast_is_off_the_stop(cfg, gk, rk):
    rate = cfg.trajectory.knee_lock_rate_radps
    stop = cfg.robot.knee_stop_angle_rad
    assert knee_on_stop(True, stop, -0.9 * rate, gk, stop)
    assert not knee_on_stop(True, stop, -1.1 * rate, gk, stop)
    assert not knee_on_stop(False, stop, -1.1 * rate, gk, stop)
    # Extending into the stop (an impact) is on it.
    assert knee_on_stop(False, stop, 8.0, gk, stop)


def _quantised_knee(cfg, true_rad: np.ndarray, rng) -> np.ndarray:
    # The 10-bit knee sensor written out independently of the plant module.
    s = cfg.sensors
    lo, hi = -0.5 * s.knee_range_rad, 0.5 * s.knee_range_rad
    steps = 2 ** s.adc_bits - 1
    noisy = true_rad + s.knee_noise_rad * rng.standard_normal(true_rad.shape)
    return lo + np.round(np.clip((noisy - lo) / (hi - lo), 0, 1) * steps) * (hi - lo) / steps


def test_detection_does_not_toggle_on_quantised_noise(cfg, gk, rk):
    rng = np.random.default_rng(7)
    stop = cfg.robot.knee_stop_angle_rad
    count = knee_count_rad(cfg)
    # Knee resting on its stop (penetrating 0.5 mrad): never released.
    on = False
    readings = _quantised_knee(cfg, np.full(20000, stop + 5e-4), rng)
    history = []
    for reading in readings:
        on = knee_on_stop(on, reading, 0.0, gk, stop)
        history.append(on)
    assert all(history)
    # Knee held flexed two counts beyond the enter band: never locked.
    on = False
    readings = _quantised_knee(cfg, np.full(20000, stop - cfg.trajectory.knee_lock_enter_rad
                                            - 2 * count), rng)
    history = []
    for reading in readings:
        on = knee_on_stop(on, reading, 0.0, gk, stop)
        history.append(on)
    assert not any(history)


# --- impact prediction -----------------------------------------------------------

def test_impact_weight_rises_linearly_over_the_horizon(cfg, gk, rk):
    horizon = cfg.trajectory.impact_horizon_s
    stop = cfg.robot.knee_stop_angle_rad
    rate = 5.0
    assert impact_weight(stop - 0.1, -rate, gk, stop) == 0.0           # flexing: no impact
    assert impact_weight(stop - 0.1, 0.0, gk, stop) == 0.0
    assert impact_weight(stop - 1.5 * horizon * rate, rate, gk, stop) == 0.0
    assert impact_weight(stop - 0.5 * horizon * rate, rate, gk, stop) == pytest.approx(0.5)
    assert impact_weight(stop - 0.25 * horizon * rate, rate, gk, stop) == pytest.approx(0.75)
    assert impact_weight(stop + 0.001, rate, gk, stop) == 1.0
    off = P.kernel_params(P.replace(cfg.trajectory, impact_horizon_s=0.0))
    assert impact_weight(stop - 0.001, rate, off, stop) == 0.0


# --- models ---------------------------------------------------------------------

def test_locked_knee_model_is_the_rigid_leg_of_table_1(cfg, rk):
    r = cfg.robot
    assert r.knee_stop_angle_rad == 0.0  # the closed forms below assume a straight stop
    inertia = (r.upper_inertia_kgm2 + r.upper_mass_kg * r.upper_com_m ** 2 + r.lower_inertia_kgm2
               + r.lower_mass_kg * (r.upper_length_m + r.lower_com_m) ** 2)
    first_moment = r.upper_mass_kg * r.upper_com_m + r.lower_mass_kg * (r.upper_length_m + r.lower_com_m)
    for theta1 in (-0.3, 0.0, 0.25):
        m, c, g = locked_knee_model(theta1, 1.3, rk, ld.PHYSICAL_MODEL)
        assert m == pytest.approx(inertia, rel=1e-12)
        assert c == 0.0
        assert g == pytest.approx(r.gravity_mps2 * first_moment * math.sin(theta1), rel=1e-12)
    assert inertia == pytest.approx(0.124, abs=5e-4)  # the figure quoted in the module doc


def test_hip_momentum_is_continuous_through_a_knee_impact(cfg, rk):
    """p1' = tau - G1 holds through the stop's impact; after it theta1' = nu (fact 1)."""
    stiffness, damping = 2e4, 200.0  # a stiff, well damped (nearly plastic) stop of our own
    # Leg behind the vertical, torque chosen so that the stop holds the knee afterwards.
    hip_torque = -0.4
    h = 1e-6

    def rates(x, _u, _params):
        th1, th2, w1, w2 = x
        knee = -max(0.0, stiffness * th2 + damping * w2) if th2 > 0.0 else 0.0
        a1, a2 = ld.forward_dynamics(th1, th2, w1, w2, hip_torque, knee, rk, ld.PHYSICAL_MODEL)
        return np.array([w1, w2, a1, a2])

    step = rk4_integrator(rates)

    def momentum(x):
        m11, m12, _ = ld.mass_matrix(x[0], x[1], rk, ld.PHYSICAL_MODEL)
        return m11 * x[2] + m12 * x[3]

    x = np.array([-0.2, -0.02, -0.8, 6.0])  # knee extending fast, 3 ms before the stop
    nu_before = locked_rate(x[1], x[2], x[3], rk, ld.PHYSICAL_MODEL)
    p0 = momentum(x)
    impulse = 0.0
    for _ in range(int(0.006 / h)):  # 3 ms of approach, the impact, 3 ms on the stop
        g_before = ld.gravity_vector(x[0], x[1], rk, ld.PHYSICAL_MODEL)[0]
        x = step(x, None, None, None, None, h)
        g_after = ld.gravity_vector(x[0], x[1], rk, ld.PHYSICAL_MODEL)[0]
        impulse += 0.5 * h * ((hip_torque - g_before) + (hip_torque - g_after))
    assert abs(x[3]) < 0.02 and abs(x[1]) < 1e-3  # the knee has stopped on the stop
    assert momentum(x) == pytest.approx(p0 + impulse, abs=1e-7)
    # After the impact the leg turns at nu (changed only by the 6 ms of torque).
    m_locked = locked_knee_model(0.0, 0.0, rk, ld.PHYSICAL_MODEL)[0]
    assert x[2] == pytest.approx(nu_before + impulse / m_locked, abs=0.01)
    # ... which is far from the rate before the impact: the jump the paper's law sees.
    assert abs(nu_before - (-0.8)) > 1.5


# --- the law -----------------------------------------------------------------------

def test_free_knee_far_from_the_stop_is_the_papers_law(cfg, rk):
    """Term for term, but for the learnt bias (here none: the integral action is off)."""
    gk = P.kernel_params(P.replace(cfg.trajectory, integral_gain_per_s2=0.0))
    state = confirmed_state(gk, rk, cfg.robot.knee_stop_angle_rad)
    rng = np.random.default_rng(3)
    for _ in range(50):
        th1d, dth1d, ddth1d = rng.uniform(-0.3, 0.3), rng.uniform(-2, 2), rng.uniform(-10, 10)
        th1 = th1d + rng.uniform(-0.005, 0.005)
        dth1 = dth1d + rng.uniform(-0.1, 0.1)          # |s| inside the boundary layer
        th2, dth2 = rng.uniform(-1.0, -0.1), rng.uniform(-3.0, 0.5)  # no impact ahead
        hybrid = hybrid_smc(th1d, dth1d, ddth1d, th1, dth1, th2, dth2, DT_S, gk, rk, state)
        paper = trajectory_smc_law(th1d, dth1d, ddth1d, th1, dth1, th2, dth2, gk, rk)
        assert hybrid == pytest.approx(paper, rel=1e-12, abs=1e-12)
        assert state[0] == 0.0


def test_locked_mode_uses_the_rigid_leg_and_the_momentum(cfg, gk, rk):
    state = confirmed_state(gk, rk, cfg.robot.knee_stop_angle_rad)
    g = cfg.trajectory
    th1d, dth1d, ddth1d = -0.2, 0.9, 5.0
    th1, dth1, th2, dth2 = -0.199, 0.92, 0.0, 0.0
    torque, s, error, gain = hybrid_smc(th1d, dth1d, ddth1d, th1, dth1, th2, dth2, DT_S, gk, rk, state)
    m, _, g1 = locked_knee_model(th1, dth1, rk, ld.PHYSICAL_MODEL)
    g1 = ld.gravity_vector(th1, th2, rk, ld.PHYSICAL_MODEL)[0]
    e = th1 - th1d
    s_expected = dth1 - (dth1d - g.locked_lambda_per_s * e)   # theta2' = 0: nu = theta1'
    tau_hat = (g.mass_factor * m * (ddth1d - g.locked_lambda_per_s * (dth1 - dth1d))
               + g.gravity_factor * g1)
    assert state[0] == 1.0
    assert s == pytest.approx(s_expected, rel=1e-9)
    assert gain == pytest.approx(g.model_error_fraction * abs(tau_hat) + g.eta_nm, rel=1e-9)
    assert torque == pytest.approx(tau_hat - gain * s / g.boundary_layer_radps, rel=1e-9)
    # The first sample on the stop: nothing learnt yet; now the locked bias only.
    assert state[_BIAS_FREE] == 0.0
    assert state[_BIAS_LOCKED] == pytest.approx(
        g.integral_gain_per_s2 * g.mass_factor * m * s * DT_S, rel=1e-9)


@pytest.mark.parametrize("integral_gain_per_s2", [0.0, 60.0])
def test_integral_action_removes_the_steady_error_of_a_model_error(cfg, rk,
                                                                   integral_gain_per_s2):
    """The leg on its stop held at theta1d, the controller's gravity 10 % low (eq 28).

    Without integral action the error settles where the layer's proportional term
    makes up the gravity the model misses: Phi K e lambda = -(1 - f_G) G1, so
    e = -(1 - f_G) G1 Phi / (K lambda), K = f |tau^| + eta. With it the error
    goes to zero and the locked bias becomes that missing torque, -(1 - f_G) G1.
    """
    g = P.replace(cfg.trajectory, integral_gain_per_s2=integral_gain_per_s2, mass_factor=1.0,
                  coriolis_factor=1.0, gravity_factor=0.9)
    gk = P.kernel_params(g)
    state = confirmed_state(gk, rk, cfg.robot.knee_stop_angle_rad)
    m_locked = locked_knee_model(0.0, 0.0, rk, ld.PHYSICAL_MODEL)[0]
    theta1d = 0.15
    th1, dth1 = theta1d, 0.0
    for _ in range(round(6.0 / DT_S)):  # the rigid leg, exact plant, semi-implicit Euler
        torque = hybrid_smc(theta1d, 0.0, 0.0, th1, dth1, 0.0, 0.0, DT_S, gk, rk, state)[0]
        g1 = ld.gravity_vector(th1, 0.0, rk, ld.PHYSICAL_MODEL)[0]
        dth1 += DT_S * (torque - g1) / m_locked
        th1 += DT_S * dth1
    g1 = ld.gravity_vector(theta1d, 0.0, rk, ld.PHYSICAL_MODEL)[0]
    missing_nm = -(1.0 - g.gravity_factor) * g1
    error = th1 - theta1d
    if integral_gain_per_s2 == 0.0:
        gain = g.model_error_fraction * abs(g.gravity_factor * g1) + g.eta_nm
        assert error == pytest.approx(
            missing_nm * g.boundary_layer_radps / (gain * g.locked_lambda_per_s), rel=0.02)
        assert abs(error) > 1e-3
    else:
        assert abs(error) < 1e-6
        assert state[_BIAS_LOCKED] == pytest.approx(missing_nm, rel=1e-4)
        assert state[_BIAS_FREE] == 0.0  # learnt in its own knee state only


def test_transition_through_the_impact_is_continuous(cfg, gk, rk):
    """Approaching the stop the law blends into the momentum form: s and tau do not jump at impact."""
    dt = 1e-3
    th1d, dth1d, ddth1d = 0.29, -0.3, -11.0
    th1, dth1 = 0.29, -0.3
    dth2 = 6.0
    m11, m12, _ = ld.mass_matrix(0.0, 0.0, rk, ld.PHYSICAL_MODEL)
    state = confirmed_state(gk, rk)  # the stop was seen in an earlier stride
    outputs = []
    n_before = round(gk.impact_horizon_s / dt) + 5
    for k in range(n_before, 0, -1):  # from 5 ms before the horizon to the impact
        th2 = -k * dt * dth2
        outputs.append(hybrid_smc(th1d, dth1d, ddth1d, th1, dth1, th2, dth2, DT_S, gk, rk, state)[:2])
    before = outputs[-1]
    # Impact: the knee stops, the hip rate jumps to nu (momentum conserved).
    m11_bent, m12_bent, _ = ld.mass_matrix(0.0, -dt * dth2, rk, ld.PHYSICAL_MODEL)
    nu = (m11_bent * dth1 + m12_bent * dth2) / m11
    after = hybrid_smc(th1d, dth1d, ddth1d, th1, nu, 0.0, 0.0, DT_S, gk, rk, state)[:2]
    assert state[0] == 1.0
    jump_hybrid = abs(after[1] - before[1])
    jump_paper = abs(trajectory_smc_law(th1d, dth1d, ddth1d, th1, nu, 0.0, 0.0, gk, rk)[1]
                     - trajectory_smc_law(th1d, dth1d, ddth1d, th1, dth1, -dt * dth2, dth2, gk,
                                          rk)[1])
    assert jump_paper > 1.5                                # the paper's s jumps by (M12/M11) th2'
    assert jump_hybrid < 0.05 * jump_paper
    assert abs(after[0] - before[0]) < 0.1                 # N m, versus several N m of K and reach
    # Far from the impact the law is still the free one (weight 0).
    assert outputs[0] == pytest.approx(trajectory_smc_law(
        th1d, dth1d, ddth1d, th1, dth1, -n_before * dt * dth2, dth2, gk, rk)[:2])


def test_hybrid_needs_its_state(gk, rk):
    with pytest.raises(ValueError, match="state array too short"):
        hybrid_smc(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, DT_S, gk, rk,
                   np.zeros(HYBRID_STATE_SIZE - 1))


def test_trajectory_step_selects_the_controller(cfg):
    """cascade.trajectory_step runs the law named by trajectory.controller (one code path)."""
    from hipwalk_control.core.gaits import NO_RAMP, SINE_SHAPE
    from hipwalk_control.core.geometry import piston_position

    assert TRAJECTORY_STATE_SIZE == ESTIMATOR_STATE_SIZE + HYBRID_STATE_SIZE
    ak, ek, rk_ = (P.kernel_params(cfg.actuator), P.kernel_params(cfg.estimator),
                   P.kernel_params(cfg.robot))
    results = {}
    for name in ("paper", "hybrid"):
        gains = P.kernel_params(P.replace(cfg.trajectory, controller=name))
        state = new_trajectory_state()
        for k in range(90):  # leg at rest at -0.2 rad, the knee extending onto its stop
            knee_rad = min(0.0, -0.06 + 2e-3 * k)
            out = trajectory_step(state, k * 1e-3,
                                  SensorSample(piston_position(-0.2, ak), knee_rad, 3e5, 3e5),
                                  1e-3, GaitArgs(0.3, math.pi, SINE_SHAPE), NO_RAMP,
                                  TrajectoryParams(gains, rk_, ek, ak, 6.0))
        results[name] = (out, state[ESTIMATOR_STATE_SIZE:].copy())
    assert results["hybrid"][1][0] == 1.0                               # knee on its stop
    assert abs(results["hybrid"][0][0] - results["paper"][0][0]) > 0.05  # a different torque
    # The knee-stop evidence is kept under the paper's law too (the on-stop flag and
    # the impact weight are the hybrid's only): a live switch starts with it.
    paper_state, hybrid_state = results["paper"][1], results["hybrid"][1]
    assert paper_state[:2].tolist() == [0.0, 0.0]
    assert paper_state[2:].tolist() == hybrid_state[2:].tolist()
    assert paper_state[4] == 1.0                                        # the stop confirmed
