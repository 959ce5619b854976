"""Tests of the truth plant against physical facts (energy, polytropic law, delays, ...)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hipwalk_control.core.leg_dynamics import coriolis_matrix, gravity_vector, mass_matrix
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import kernel_params, replace
from source_tree import CONFIG_DIR
from hipwalk_control.core.pneumatics import chamber_volumes, tube_delay_s
from hipwalk_sim.core import plant as P
from hipwalk_sim.core import sensors as S
from hipwalk_sim.core.closed_loop import run_closed_loop


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG_DIR)


def _kp(*objs):
    return tuple(kernel_params(o) for o in objs)


def _free_swing(cfg, duration_s=2.0, step_s=None):
    """Frictionless leg, closed valve, undamped knee stop: a conservative system."""
    act = replace(cfg.actuator, viscous_friction_nspm=0.0, coulomb_friction_n=0.0)
    robot = replace(cfg.robot, knee_stop_damping_nms_per_rad=0.0)
    sim = cfg.sim if step_s is None else replace(cfg.sim, step_s=step_s)
    state, hist = P.new_plant(robot, act, sim, theta1_rad=0.3, theta2_rad=-0.2,
                              dtheta1_radps=1.0, p1_pa=2.0e5, p2_pa=3.0e5)
    rk, ak, sk = _kp(robot, act, sim)
    n_sub = int(round(1e-3 / sim.step_s))
    rows, contact = [], 0.0
    for _ in range(int(round(duration_s / 1e-3))):
        contact += P.plant_advance(state, hist, 0.0, n_sub, rk, ak, sk)
        rows.append(state.copy())
    return np.array(rows), contact, (rk, ak, sk)


def test_free_swing_conserves_energy_through_cylinder_and_knee_stop(cfg):
    rows, contacts, (rk, ak, sk) = _free_swing(cfg)
    energies = np.array([P.plant_energy(r, rk, ak, sk) for r in rows])
    total = energies.sum(axis=1)
    mechanical = energies[:, 0] + energies[:, 1]
    # The test is only meaningful if energy really moves between the leg, the
    # gas springs and the knee stop.
    assert contacts > 0
    assert np.ptp(energies[:, 2]) > 0.05
    assert np.ptp(mechanical) > 0.05
    # RK4 is not symplectic: allow a drift of 5e-4 of the exchanged energy.
    assert np.max(np.abs(total - total[0])) < 5e-4 * np.ptp(mechanical)


def test_closed_chamber_is_polytropic(cfg):
    rows, _, (rk, ak, sk) = _free_swing(cfg, duration_s=1.0)
    x = np.array([P.piston_position(r[P.THETA1], ak) for r in rows])
    v = np.array([chamber_volumes(xi, ak) for xi in x])
    alpha = cfg.actuator.alpha_work
    pv1 = rows[:, P.P1] * v[:, 0] ** alpha
    pv2 = rows[:, P.P2] * v[:, 1] ** alpha
    assert np.ptp(x) > 0.01  # the piston really moved
    assert np.ptp(rows[:, P.P1]) > 1e4
    assert np.ptp(pv1) / pv1[0] < 1e-6
    assert np.ptp(pv2) / pv2[0] < 1e-6


def test_knee_stop_pushes_only_when_penetrating(cfg):
    rk = kernel_params(cfg.robot)
    stop = cfg.robot.knee_stop_angle_rad
    k = cfg.robot.knee_stop_stiffness_nm_per_rad
    c = cfg.robot.knee_stop_damping_nms_per_rad
    assert P.knee_stop_torque(stop - 0.1, 5.0, rk, 1.0) == 0.0
    assert P.knee_stop_torque(stop, 5.0, rk, 1.0) == 0.0
    assert P.knee_stop_torque(stop + 0.01, 0.0, rk, 1.0) == pytest.approx(-k * 0.01)
    assert P.knee_stop_torque(stop + 0.01, 0.3, rk, 1.0) == pytest.approx(-(k * 0.01 + c * 0.3))
    # Leaving the stop fast: the damper would pull, a stop cannot.
    assert P.knee_stop_torque(stop + 0.001, -5.0, rk, 1.0) == 0.0
    assert P.knee_stop_torque(stop + 0.01, 0.3, rk, 0.0) == 0.0  # switched off


def test_knee_stop_torque_enters_the_knee_row_only(cfg):
    rk, ak, sk = _kp(cfg.robot, cfg.actuator, cfg.sim)
    th1, th2, w1, w2, p1, p2 = -0.25, cfg.robot.knee_stop_angle_rad + 0.02, 0.4, 0.7, 3e5, 2e5
    d = P.plant_derivatives((th1, th2, w1, w2, p1, p2, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0),
                            P.PlantParams(rk, ak, sk))
    m11, m12, m22 = mass_matrix(th1, th2, rk, 0)
    c11, c12, c21, c22 = coriolis_matrix(th1, th2, w1, w2, rk, 0)
    g1, g2 = gravity_vector(th1, th2, rk, 0)
    hip = m11 * d[2] + m12 * d[3] + c11 * w1 + c12 * w2 + g1
    knee = m12 * d[2] + m22 * d[3] + c21 * w1 + c22 * w2 + g2
    # Independent cylinder torque: Fig 7 geometry written out here.
    a, b, gam = (cfg.actuator.lever_length_m, cfg.actuator.leg_attach_m,
                 cfg.actuator.lever_angle_rad)
    cyl = math.sqrt(a * a + b * b - 2 * a * b * math.cos(gam - th1))
    arm = a * b * math.sin(gam - th1) / cyl
    dx = -arm * w1
    act = cfg.actuator
    force = (p1 * act.piston_area_m2 - p2 * act.annulus_area_m2
             - act.ambient_pressure_pa * act.rod_area_m2
             - act.viscous_friction_nspm * dx
             - act.coulomb_friction_n * math.tanh(dx / cfg.sim.coulomb_smoothing_mps))
    assert hip == pytest.approx(-arm * force, rel=1e-9, abs=1e-12)
    k = cfg.robot.knee_stop_stiffness_nm_per_rad
    c = cfg.robot.knee_stop_damping_nms_per_rad
    assert knee == pytest.approx(-(k * 0.02 + c * w2), rel=1e-9)


def test_friction_opposes_motion(cfg):
    ak, sk = _kp(cfg.actuator, cfg.sim)
    fast = 100 * cfg.sim.coulomb_smoothing_mps
    expected = cfg.actuator.viscous_friction_nspm * fast + cfg.actuator.coulomb_friction_n
    assert P.friction_force(fast, ak, sk) == pytest.approx(expected, rel=1e-6)
    assert P.friction_force(-fast, ak, sk) == pytest.approx(-expected, rel=1e-6)
    assert P.friction_force(0.0, ak, sk) == 0.0


def test_spool_follows_second_order_step_response(cfg):
    # Spool alone: command a step within the overlap so that no air flows.
    act = cfg.actuator
    rk, ak, sk = _kp(cfg.robot, act, cfg.sim)
    state, hist = P.new_plant(cfg.robot, act, cfg.sim)
    u = 0.5 * act.spool_overlap_m
    wn = 2 * math.pi * act.spool_natural_freq_hz
    z = act.spool_damping_ratio
    wd = wn * math.sqrt(1 - z * z)
    n_sub = int(round(1e-4 / cfg.sim.step_s)) or 1
    h = n_sub * cfg.sim.step_s
    times, spool = [], []
    for k in range(1, 200):
        P.plant_advance(state, hist, u, n_sub, rk, ak, sk)
        times.append(k * h)
        spool.append(state[P.SPOOL])
    t = np.array(times)
    exact = u * (1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z)
                                             * np.sin(wd * t)))
    assert np.max(np.abs(np.array(spool) - exact)) < 1e-3 * u
    # No flow through a closed (overlapped) valve.
    assert state[P.P1] == pytest.approx(P.balanced_pressures(act)[0], rel=1e-3)


def test_tube_delays_the_pressure_response(cfg):
    """Open the valve at t = 0: chamber 1 reacts one tube delay later (not before)."""
    act = cfg.actuator
    sim = replace(cfg.sim, step_s=2.5e-5)
    delay = tube_delay_s(kernel_params(act))
    assert delay > 4 * sim.step_s
    results = {}
    for length in (act.tube_length_m, 0.0):
        a = replace(act, tube_length_m=length)
        rk, ak, sk = _kp(cfg.robot, a, sim)
        state, hist = P.new_plant(cfg.robot, a, sim)
        p0 = state[P.P1]
        trace = []
        for _ in range(int(round(3 * delay / sim.step_s))):
            P.plant_step(state, hist, act.spool_max_m, rk, ak, sk)
            trace.append(state[P.P1] - p0)
        results[length] = np.array(trace)
    t = np.arange(1, results[0.0].size + 1) * sim.step_s
    with_tube, no_tube = results[act.tube_length_m], results[0.0]
    # Without a tube, the pressure moves as soon as the spool opens (spool lag only).
    assert no_tube[t <= delay].max() > 100.0
    # With the tube: nothing reaches the chamber before the delay ...
    assert np.max(np.abs(with_tube[t < delay - sim.step_s])) < 1e-6
    # ... and it does afterwards.
    assert with_tube[-1] > 1000.0


def test_halving_the_step_changes_little(cfg):
    """Closed loop with exact sensors (quantisation would amplify any difference)."""
    h = cfg.sim.step_s
    runs = []
    for step in (h, h / 2):
        c = dataclasses.replace(cfg, sim=replace(cfg.sim, step_s=step))
        runs.append(run_closed_loop(c, "brisk", duration_s=2.0, ideal_sensors=True).series)
    a, b = runs
    assert np.max(np.abs(a["theta1"] - b["theta1"])) < 2e-4      # rad
    assert np.max(np.abs(a["theta2"] - b["theta2"])) < 1e-3      # rad
    assert np.max(np.abs(a["p1"] - b["p1"])) < 1000.0            # Pa, ~1 ADC count
    assert np.max(np.abs(a["force_measured"] - b["force_measured"])) < 0.3   # N
    assert np.any(a["knee_contact"] > 0)  # the impacts are part of the comparison


def test_quantise_and_sensors(cfg):
    s = cfg.sensors
    sk, ak = _kp(s, cfg.actuator)
    lsb = s.position_range_m / (2 ** s.adc_bits - 1)
    values = np.linspace(-0.01, 0.11, 5001)
    q = np.array([S.quantise(v, 0.0, s.position_range_m, float(s.adc_bits)) for v in values])
    assert np.unique(q).size <= 2 ** s.adc_bits
    assert q.min() == 0.0 and q.max() == pytest.approx(s.position_range_m)
    inside = (values > 0) & (values < s.position_range_m)
    assert np.max(np.abs(q - values)[inside]) <= 0.5 * lsb + 1e-15
    state, _ = P.new_plant(cfg.robot, cfg.actuator, cfg.sim, theta1_rad=0.1, theta2_rad=-0.3)
    exact = S.sample_sensors(state, 0.0, 0.0, 0.0, 0.0, sk, ak, True)
    assert exact == (P.piston_position(0.1, ak), -0.3, state[P.P1], state[P.P2])
    # Noise: 1-sigma from the parameters, then quantised (statistics over draws).
    rng = np.random.default_rng(0)
    draws = rng.standard_normal((4000, 4))
    meas = np.array([S.sample_sensors(state, *d, sk, ak, False) for d in draws])
    p_sigma_expected = math.hypot(s.pressure_noise_pa,
                                  (s.pressure_max_pa - s.pressure_min_pa)
                                  / (2 ** s.adc_bits - 1) / math.sqrt(12))
    assert np.std(meas[:, 2]) == pytest.approx(p_sigma_expected, rel=0.1)
    assert abs(np.mean(meas[:, 2]) - state[P.P1]) < 100.0
    # Fewer bits, coarser steps.
    coarse = replace(s, adc_bits=6)
    m6 = S.sample_sensors(state, 0.0, 0.0, 0.0, 0.0, kernel_params(coarse), ak, False)
    step6 = s.position_range_m / 63
    assert abs(m6[0] / step6 - round(m6[0] / step6)) < 1e-9


def test_new_plant_rejects_bad_initial_state(cfg):
    with pytest.raises(ValueError):
        P.new_plant(cfg.robot, cfg.actuator, cfg.sim, theta1_rad=1.2)   # piston beyond the stroke
    with pytest.raises(ValueError):
        P.new_plant(cfg.robot, cfg.actuator, cfg.sim, p1_pa=-1.0)
    with pytest.raises(ValueError):
        P.new_plant(cfg.actuator, cfg.robot, cfg.sim)
    state, hist = P.new_plant(cfg.robot, cfg.actuator, cfg.sim)
    assert state.shape == (P.PLANT_STATE_SIZE,)
    assert hist.shape == (P.history_length(cfg.actuator, cfg.sim.step_s), P.HIST_SIZE)
    # Zero pneumatic force at the balanced initial pressures.
    act = cfg.actuator
    force = (state[P.P1] * act.piston_area_m2 - state[P.P2] * act.annulus_area_m2
             - act.ambient_pressure_pa * act.rod_area_m2)
    assert abs(force) < 1e-9


@pytest.mark.parametrize("restitution", [0.0, 0.5])
def test_end_caps_stop_the_piston_with_restitution_and_keep_the_knee_impulse_free(cfg, restitution):
    """A piston driven into either cap stays on it (no exception); the impact follows e."""
    from hipwalk_control.core.geometry import piston_position, piston_velocity
    from hipwalk_control.core.leg_dynamics import PHYSICAL_MODEL, mass_matrix

    sim = replace(cfg.sim, end_cap_restitution=restitution)
    rk, ak, sk = _kp(cfg.robot, cfg.actuator, sim)
    for spool in (cfg.actuator.spool_max_m, -cfg.actuator.spool_max_m):
        state, hist = P.new_plant(cfg.robot, cfg.actuator, sim)
        for _ in range(2000):  # 1 s of full flow one way: far past where the stroke ends
            P.plant_step(state, hist, spool, rk, ak, sk)
            x = piston_position(state[P.THETA1], ak)
            assert -1e-12 <= x <= cfg.actuator.stroke_m + 1e-12
        assert np.all(np.isfinite(state))
    # One impact by hand: into the far cap at 0.5 m/s.
    state, hist = P.new_plant(cfg.robot, cfg.actuator, sim)
    x_end = cfg.actuator.stroke_m
    from hipwalk_control.core.geometry import moment_arm, theta1_from_piston
    state[P.THETA1] = theta1_from_piston(x_end + 1e-4, ak)
    state[P.DTHETA1] = -0.5 / moment_arm(state[P.THETA1], ak)  # x' = -r theta1' = +0.5 m/s
    before = state.copy()
    assert P.end_caps(state, rk, ak, sk) == 1.0
    assert piston_position(state[P.THETA1], ak) == pytest.approx(x_end, abs=1e-12)
    assert state[P.DTHETA1] == pytest.approx(-restitution * before[P.DTHETA1], rel=1e-12)
    assert piston_velocity(state[P.THETA1], state[P.DTHETA1], ak) == pytest.approx(
        -restitution * 0.5, rel=1e-2)  # the moment arm at the cap differs a little
    # Knee row of M dq' = (J, 0): the lower leg's momentum about the knee is unchanged.
    _, m12, m22 = mass_matrix(state[P.THETA1], state[P.THETA2], rk, PHYSICAL_MODEL)
    assert m12 * (state[P.DTHETA1] - before[P.DTHETA1]) + m22 * (
        state[P.DTHETA2] - before[P.DTHETA2]) == pytest.approx(0.0, abs=1e-12)
    # Compressed chamber 2 (rod side) got the pressure of its smaller volume.
    assert state[P.P2] < before[P.P2]
    assert P.end_caps(state, rk, ak, sk) == 0.0  # on the cap: nothing more to do


def test_a_diverging_plant_raises_plant_failure_naming_what_left_its_range():
    from hipwalk_sim.core.simulated_leg import PlantFailure, SimulatedLeg

    config = load_config(CONFIG_DIR, overrides={"actuator.spool_natural_freq_hz": 3000.0})
    leg = SimulatedLeg(config, seed=0)
    # 2 pi f h = 9.4 for the 0.5 ms RK4 step: the spool's own dynamics blow up first.
    with pytest.raises(PlantFailure, match=r"spool rate = nan\).*diverged"):
        for _ in range(1000):  # within ~0.1 s
            leg.advance(config.actuator.valve_current_center_a + 0.004)
    nominal_config = load_config(CONFIG_DIR)
    nominal = SimulatedLeg(nominal_config, seed=0)
    for _ in range(1000):  # no failure
        nominal.advance(nominal_config.actuator.valve_current_center_a + 0.004)
