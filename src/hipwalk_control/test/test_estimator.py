"""Tests of the state estimator on known signals, sampled and quantised like the rig.

The quantisation and noise are done here with plain numpy (independent of the
plant's sensor model); the references are analytic derivatives.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from hipwalk_control.core import estimator as est_mod
from hipwalk_control.core.estimator import (ESTIMATOR_STATE_SIZE, StateEstimator, estimator_update,
                                       force_rate_update, new_estimator_state, observer_gains)
from hipwalk_control.core.geometry import piston_position
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import kernel_params
from source_tree import CONFIG_DIR

DT = 1e-3


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG_DIR)


def _quantise(values, lo, hi, bits):
    counts = np.clip(np.round((values - lo) / (hi - lo) * (2 ** bits - 1)), 0, 2 ** bits - 1)
    return lo + counts * (hi - lo) / (2 ** bits - 1)


def _run(cfg, piston, theta2, p1, p2, est=None):
    est_k = kernel_params(cfg.estimator if est is None else est)
    act_k = kernel_params(cfg.actuator)
    state = new_estimator_state()
    out = np.empty((piston.size, 9))
    for k in range(piston.size):
        out[k] = estimator_update(state, float(piston[k]), float(theta2[k]), float(p1[k]),
                                  float(p2[k]), DT, est_k, act_k)
    return out


def _fit_phase(t, signal, omega):
    """Amplitude and phase of the omega component of ``signal`` (least squares)."""
    basis = np.column_stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(basis, signal, rcond=None)
    return math.hypot(coef[0], coef[1]), math.atan2(coef[1], coef[0])


def test_observer_gains_place_a_triple_pole():
    # Independent check: eigenvalues of the error dynamics (I - K H) F.
    for fc in (5.0, 20.0, 40.0, 100.0):
        alpha, beta, gamma = observer_gains(fc, DT)
        f = np.array([[1, DT, DT * DT / 2], [0, 1, DT], [0, 0, 1]])
        k = np.array([[alpha], [beta / DT], [2 * gamma / DT ** 2]])
        h = np.array([[1.0, 0.0, 0.0]])
        eig = np.linalg.eigvals((np.eye(3) - k @ h) @ f)
        pole = math.exp(-2 * math.pi * fc * DT)
        # A triple root is ill-conditioned (perturbation ~ eps^(1/3)).
        assert np.allclose(eig, pole, atol=1e-4), (fc, eig, pole)


def test_state_size():
    assert new_estimator_state().shape == (ESTIMATOR_STATE_SIZE,)


@pytest.mark.parametrize("gait", ["average", "brisk"])
def test_velocity_from_quantised_piston_sensor(cfg, gait):
    """theta1 = -A sin(wt), sensed through the piston, 10-bit ADC plus noise."""
    g = cfg.gaits.get(gait)
    a, w = g.amplitude_rad, g.omega_radps
    t = np.arange(0.0, 4.0, DT)
    theta1 = -a * np.sin(w * t)
    dtheta1 = -a * w * np.cos(w * t)
    act_k = kernel_params(cfg.actuator)
    x = np.array([piston_position(float(th), act_k) for th in theta1])
    rng = np.random.default_rng(3)
    sens = cfg.sensors
    x_meas = _quantise(x + sens.position_noise_m * rng.standard_normal(t.size), 0.0,
                       sens.position_range_m, sens.adc_bits)
    # Knee: a slow sinusoid too (its own scale).
    theta2 = -0.2 * (1 - np.cos(w * t))
    dtheta2 = -0.2 * w * np.sin(w * t)
    half = sens.knee_range_rad / 2
    th2_meas = _quantise(theta2 + sens.knee_noise_rad * rng.standard_normal(t.size), -half, half,
                         sens.adc_bits)
    p = np.full(t.size, 3e5)
    out = _run(cfg, x_meas, th2_meas, p, p)
    skip = t >= 0.5  # initial transient of the observers
    # The positions are passed through unfiltered (not low-passed).
    th1_from_x = out[:, 0]
    assert np.max(np.abs(th1_from_x - theta1)[skip]) < 4e-3  # about 2 counts + noise
    assert np.array_equal(out[:, 2], th2_meas)
    assert np.array_equal(out[:, 4], x_meas)
    # Velocity error: one count of theta1 is ~1.2 mrad; a plain finite
    # difference would be ~1 rad/s noisy (docs/MODEL.md §8). Bound it at 0.03 rad/s RMS.
    err = out[:, 1] - dtheta1
    rms = float(np.sqrt(np.mean(err[skip] ** 2)))
    assert rms < 0.03, rms
    fd = np.diff(th1_from_x) / DT
    assert rms < 0.2 * np.sqrt(np.mean((fd - dtheta1[1:])[skip[1:]] ** 2))
    # Lag: the phase of the estimate against the true velocity, as a time delay.
    _, ph_true = _fit_phase(t[skip], dtheta1[skip], w)
    amp_est, ph_est = _fit_phase(t[skip], out[skip, 1], w)
    lag_s = np.angle(np.exp(1j * (ph_true - ph_est))) / w
    # Type-3 loop: lag 8 w^2 / wc^3, 0.4 ms at 1 Hz and 15 Hz (a 2nd-order
    # filtered differentiator at 15 Hz would lag about 15 ms).
    assert abs(lag_s) < 0.6e-3, lag_s
    assert abs(amp_est / (a * w) - 1.0) < 0.02
    # Knee velocity.
    err2 = out[:, 3] - dtheta2
    assert float(np.sqrt(np.mean(err2[skip] ** 2))) < 0.1
    # Piston velocity against the analytic x' (dx/dt of the exact x(t)).
    dx_true = np.gradient(x, DT)
    assert float(np.sqrt(np.mean((out[:, 5] - dx_true)[skip] ** 2))) < 5e-3


def test_acceleration_of_a_parabola_and_sinusoid(cfg):
    """x'' of exact (unquantised) signals: the 4-state observer has no steady-state error."""
    t = np.arange(0.0, 2.0, DT)
    th2 = np.zeros_like(t)
    p = np.full(t.size, 3e5)
    # A cubic is followed exactly once the transient has died out.
    x = 0.02 + 0.01 * t + 0.015 * t ** 2 - 0.004 * t ** 3
    ddx = 0.03 - 0.024 * t
    out = _run(cfg, x, th2, p, p)
    assert np.max(np.abs(out[t > 1.5, 6] - ddx[t > 1.5])) < 1e-6
    # A 1 Hz sinusoid (the brisk gait's frequency): small amplitude error,
    # almost no lag (a 2nd-order 10 Hz low-pass would lag about 22 ms).
    w = 2 * math.pi
    x = 0.05 + 0.01 * np.sin(w * t)
    ddx = -0.01 * w ** 2 * np.sin(w * t)
    out = _run(cfg, x, th2, p, p)
    skip = t > 0.5
    assert np.max(np.abs(out[skip, 6] - ddx[skip])) < 0.1 * 0.01 * w ** 2
    amp, ph = _fit_phase(t[skip], out[skip, 6], w)
    amp0, ph0 = _fit_phase(t[skip], ddx[skip], w)
    assert abs(np.angle(np.exp(1j * (ph0 - ph))) / w) < 5e-3
    assert abs(amp / amp0 - 1.0) < 0.1


def test_pressures_pass_through(cfg):
    st = new_estimator_state()
    est_k, act_k = kernel_params(cfg.estimator), kernel_params(cfg.actuator)
    out = estimator_update(st, 0.05, 0.0, 2.5e5, 1.5e5, DT, est_k, act_k)
    assert out[7] == 2.5e5 and out[8] == 1.5e5
    assert out[1] == 0.0 and out[5] == 0.0  # first sample: zero rates


def test_force_rate_of_a_ramp_and_sinusoid(cfg):
    est_k = kernel_params(cfg.estimator)
    st = new_estimator_state()
    t = np.arange(0.0, 1.0, DT)
    rates = np.array([force_rate_update(st, 5.0 + 30.0 * tk, DT, est_k) for tk in t])
    assert abs(rates[-1] - 30.0) < 1e-6  # a ramp is followed exactly
    st2 = new_estimator_state()
    f = 20.0 * np.sin(2 * math.pi * 2.0 * t)
    df = 20.0 * 2 * math.pi * 2.0 * np.cos(2 * math.pi * 2.0 * t)
    rates = np.array([force_rate_update(st2, fk, DT, est_k) for fk in f])
    # Type-3 loop: amplitude error about 3 (f/fc)^2, no first-order lag.
    bound = 3.0 * (2.0 / cfg.estimator.velocity_cutoff_hz) ** 2 + 0.01
    assert np.max(np.abs(rates - df)[t > 0.3]) < bound * np.max(np.abs(df))


def test_bad_dt_raises(cfg):
    st = new_estimator_state()
    with pytest.raises(ValueError):
        estimator_update(st, 0.05, 0.0, 1e5, 1e5, 0.0, kernel_params(cfg.estimator),
                         kernel_params(cfg.actuator))


def test_wrapper_matches_kernel_and_resets(cfg):
    e = StateEstimator(cfg.estimator, cfg.actuator)
    a = e.update(0.05, 0.0, 2e5, 2e5, DT)
    b = e.update(0.0501, 0.0, 2e5, 2e5, DT)
    assert b[5] > 0.0  # moving forward in x
    e.reset()
    assert np.all(e.state == 0.0)
    assert e.update(0.05, 0.0, 2e5, 2e5, DT) == a
    with pytest.raises(ValueError):
        StateEstimator(cfg.actuator, cfg.estimator)
    assert est_mod.ESTIMATOR_STATE_SIZE == e.state.size
