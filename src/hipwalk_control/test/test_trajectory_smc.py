"""Trajectory SMC (eqs 19-28) on an ideal torque actuator.

The plant here is the leg's own full two-link forward dynamics (physical
model, no knee stop, free knee), integrated with RK4; the controller runs at
the control rate of gains.yaml (1 kHz) with a zero-order hold and sees the
exact state. Its model carries the error of eqs (26)-(28) from gains.yaml.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from hipwalk_control.core import leg_dynamics as ld
from hipwalk_control.core.gaits import gait_reference
from hipwalk_control.core.config import load_config
from hipwalk_control.core.kernel import rk4_integrator
from hipwalk_control.core.params import kernel_params, replace
from source_tree import CONFIG_DIR
from hipwalk_control.core.trajectory_smc import TrajectoryController, sat, trajectory_smc

GAIT_NAMES = ("stroll", "average", "brisk")
SUBSTEPS = 4                 # RK4 steps of the plant per control period (0.25 ms)
DURATION_S = 4.0             # one stroll period, four brisk periods
REACH_BOUND_S = 1.0          # measured: 0 (stroll), 0.07 s (average), 0.24 s (brisk)
S_SLACK = 0.05               # |s| <= (1 + S_SLACK) Phi after reaching (zero-order hold)
ERROR_SLACK_RAD = 0.002      # |e| <= Phi/lambda + slack, 5/lambda after reaching
TORQUE_BOUND_NM = 2.5        # docs/MODEL.md §4: expect 1-2 N m


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG_DIR)


@pytest.fixture(scope="module")
def rk(cfg):
    return kernel_params(cfg.robot)


def simulate(cfg, gait, gains, flip_switching_sign=False, duration_s=DURATION_S):
    """Closed loop from rest, leg hanging straight; returns t, s, e, tau arrays."""
    rk = kernel_params(cfg.robot)
    gk = kernel_params(gains)
    dt = cfg.control.period_s
    h = dt / SUBSTEPS
    x = np.zeros(4)  # theta1, theta2, dtheta1, dtheta2

    def f(state, tau, _params):
        a1, a2 = ld.forward_dynamics(state[0], state[1], state[2], state[3], tau, 0.0, rk,
                                     ld.PHYSICAL_MODEL)
        return np.array([state[2], state[3], a1, a2])

    step = rk4_integrator(f)
    n = int(round(duration_s / dt))
    out = np.full((n, 4), np.nan)
    for k in range(n):
        t = k * dt
        tau, s, _, e, gain = trajectory_smc(t, x[0], x[2], x[1], x[3], gait.amplitude_rad,
                                            gait.omega_radps, gk, rk)
        if flip_switching_sign:  # the paper's printed tau^ + K sat(s/Phi)
            tau += 2.0 * gain * sat(s / gains.boundary_layer_radps)
        out[k] = t, s, e, tau
        if not (abs(x[0]) < 4.0 and abs(x[2]) < 100.0):
            break  # diverged: keep what we have
        for _ in range(SUBSTEPS):  # zero-order hold of tau over the control period
            x = step(x, tau, tau, tau, None, h)
    out = out[~np.isnan(out[:, 0])]
    return out[:, 0], out[:, 1], out[:, 2], out[:, 3]


def tracking_bounds_hold(t, s, e, gains) -> bool:
    phi, lam = gains.boundary_layer_radps, gains.lambda_per_s
    inside = np.nonzero(np.abs(s) <= phi)[0]
    if len(inside) == 0 or t[-1] < DURATION_S - 0.01:
        return False
    t_reach = t[inside[0]]
    after = t >= t_reach
    settled = t >= t_reach + 5.0 / lam
    return bool(t_reach <= REACH_BOUND_S
                and np.abs(s[after]).max() <= (1.0 + S_SLACK) * phi
                and np.abs(e[settled]).max() <= phi / lam + ERROR_SLACK_RAD)


# --- sat -----------------------------------------------------------------------

def test_sat():
    assert sat(0.0) == 0.0
    assert sat(0.25) == 0.25 and sat(-0.25) == -0.25
    assert sat(1.0) == 1.0 and sat(-1.0) == -1.0
    assert sat(7.0) == 1.0 and sat(-7.0) == -1.0
    xs = np.linspace(-3.0, 3.0, 601)
    ys = np.array([sat(x) for x in xs])
    assert np.all(np.abs(ys) <= 1.0)
    np.testing.assert_allclose(ys, -np.array([sat(-x) for x in xs]))  # odd
    assert np.abs(np.diff(ys)).max() <= np.diff(xs).max() + 1e-15   # continuous, slope <= 1


# --- the law at a state ----------------------------------------------------------

def exact_gains(cfg, **changes):
    """Controller that knows the true model (factors 1)."""
    return replace(cfg.trajectory, mass_factor=1.0, coriolis_factor=1.0, gravity_factor=1.0, **changes)


@pytest.mark.parametrize("model", ("physical", "paper"))
def test_on_the_trajectory_true_model_gives_desired_acceleration(cfg, rk, model):
    """e = 0, s = 0: tau = tau^ is the inverse dynamics, so the full leg accelerates as theta1d''."""
    gains = exact_gains(cfg, leg_model=model)
    gk = kernel_params(gains)
    rng = np.random.default_rng(10)
    for name in GAIT_NAMES:
        gait = cfg.gaits.get(name)
        for _ in range(30):
            t = rng.uniform(0.0, 4.0)
            th2, dth2 = rng.uniform(-2.5, 0.2), rng.uniform(-5.0, 5.0)
            th1d, dth1d, ddth1d = gait_reference(t, gait.amplitude_rad, gait.omega_radps)
            tau, s, th1d_out, e, gain = trajectory_smc(t, th1d, dth1d, th2, dth2, gait.amplitude_rad,
                                                       gait.omega_radps, gk, rk)
            assert s == 0.0 and e == 0.0 and th1d_out == th1d
            acc1, _ = ld.forward_dynamics(th1d, th2, dth1d, dth2, tau, 0.0, rk, gk.leg_model_id)
            assert acc1 == pytest.approx(ddth1d, abs=1e-9)
            assert gain == pytest.approx(gains.model_error_fraction * abs(tau) + gains.eta_nm, rel=1e-12)


def sampled_states(cfg, n, seed, s_range):
    """(gait, t, theta1, theta2, dtheta1, dtheta2, s) with the requested |s| range."""
    rng = np.random.default_rng(seed)
    lam = cfg.trajectory.lambda_per_s
    for k in range(n):
        gait = cfg.gaits.get(GAIT_NAMES[k % 3])
        t = rng.uniform(0.0, 4.0)
        th1d, dth1d, _ = gait_reference(t, gait.amplitude_rad, gait.omega_radps)
        e = rng.uniform(-0.1, 0.1)
        s = rng.choice((-1.0, 1.0)) * rng.uniform(*s_range)
        th2, dth2 = rng.uniform(-2.5, 0.2), rng.uniform(-8.0, 8.0)
        yield gait, t, th1d + e, th2, s + dth1d - lam * e, dth2, s


def sdot(cfg, rk, gk, gait, t, th1, th2, dth1, dth2, flip=False):
    """ds/dt on the true leg (full two-link dynamics, leg model of the gains)."""
    tau, s, _, _, gain = trajectory_smc(t, th1, dth1, th2, dth2, gait.amplitude_rad, gait.omega_radps,
                                        gk, rk)
    if flip:
        tau += 2.0 * gain * sat(s / gk.boundary_layer_radps)
    _, dth1d, ddth1d = gait_reference(t, gait.amplitude_rad, gait.omega_radps)
    acc1, _ = ld.forward_dynamics(th1, th2, dth1, dth2, tau, 0.0, rk, gk.leg_model_id)
    return s, acc1 - (ddth1d - gk.lambda_per_s * (dth1 - dth1d)), gain


@pytest.mark.parametrize("model", ("physical", "paper"))
@pytest.mark.parametrize("fraction", (0.0, None))
def test_sliding_condition_outside_layer(cfg, rk, model, fraction):
    """True model, |s| > Phi: s (M~ s' + C~ s) <= -eta |s|, and = -K |s| exactly.

    This is the reduced-model form of Slotine & Li's condition: on the true
    leg M~ s' + C~ s = (tau^ - tau_r) - K sat(s/Phi), tau^ = tau_r here.
    (The plain d/dt(s^2/2) <= -(eta/M~)|s| is not implied for every |s|: C~
    changes sign with the free knee's velocity.) With the switching sign
    flipped the condition fails at every sample.
    """
    fraction = cfg.trajectory.model_error_fraction if fraction is None else fraction
    gains = exact_gains(cfg, leg_model=model, model_error_fraction=fraction)
    gk = kernel_params(gains)
    phi, eta = gains.boundary_layer_radps, gains.eta_nm
    for gait, t, th1, th2, dth1, dth2, s_set in sampled_states(cfg, 300, 11, (1.0001 * phi, 8.0 * phi)):
        s, ds, gain = sdot(cfg, rk, gk, gait, t, th1, th2, dth1, dth2)
        assert s == pytest.approx(s_set, abs=1e-12) and abs(s) > phi
        m_red, c_red, _ = ld.reduced_model(th1, th2, dth1, dth2, rk, gk.leg_model_id)
        value = s * (m_red * ds + c_red * s)
        assert value <= -eta * abs(s) + 1e-9
        assert value == pytest.approx(-gain * abs(s), abs=1e-9)
        if fraction == 0.0:
            assert gain == eta
        s, ds, _ = sdot(cfg, rk, gk, gait, t, th1, th2, dth1, dth2, flip=True)
        assert s * (m_red * ds + c_red * s) >= eta * abs(s) - 1e-9


def test_inside_layer_is_linear_feedback(cfg, rk):
    """|s| < Phi, true model: M~ s' + C~ s = -(K/Phi) s."""
    gains = exact_gains(cfg)
    gk = kernel_params(gains)
    phi = gains.boundary_layer_radps
    for gait, t, th1, th2, dth1, dth2, _ in sampled_states(cfg, 100, 12, (0.0, 0.999 * phi)):
        s, ds, gain = sdot(cfg, rk, gk, gait, t, th1, th2, dth1, dth2)
        m_red, c_red, _ = ld.reduced_model(th1, th2, dth1, dth2, rk, gk.leg_model_id)
        assert m_red * ds + c_red * s == pytest.approx(-gain * s / phi, abs=1e-9)


# --- closed loop on the ideal actuator ---------------------------------------------

@pytest.mark.parametrize("name", GAIT_NAMES)
def test_tracks_every_gait_with_model_error(cfg, name):
    gains = cfg.trajectory
    # The robustness case of the paper (eqs 26-28) must be what gains.yaml holds.
    assert (gains.mass_factor, gains.coriolis_factor, gains.gravity_factor) == (0.9, 0.8, 0.9)
    assert gains.leg_model == "physical" and cfg.control.rate_hz == 1000.0
    t, s, e, tau = simulate(cfg, cfg.gaits.get(name), gains)
    assert tracking_bounds_hold(t, s, e, gains), (
        f"reach {t[np.argmax(np.abs(s) <= gains.boundary_layer_radps)]:.3f} s, "
        f"max|s| after {np.abs(s[np.argmax(np.abs(s) <= gains.boundary_layer_radps):]).max():.3f}, "
        f"max|e| {np.abs(e[t > 1.5]).max():.4f}")
    assert np.abs(tau).max() <= TORQUE_BOUND_NM


def test_flipped_switching_sign_does_not_track(cfg):
    t, s, e, _ = simulate(cfg, cfg.gaits.get("average"), cfg.trajectory, flip_switching_sign=True)
    assert not tracking_bounds_hold(t, s, e, cfg.trajectory)


def test_no_switching_gain_with_large_model_error_does_not_track(cfg):
    # K = eta ~ 0 (fraction 0, eta tiny) while the model is half the truth.
    gains = replace(cfg.trajectory, model_error_fraction=0.0, eta_nm=1e-6, mass_factor=0.5,
                    coriolis_factor=0.5, gravity_factor=0.5)
    t, s, e, _ = simulate(cfg, cfg.gaits.get("average"), gains)
    assert not tracking_bounds_hold(t, s, e, gains)
    assert np.abs(e[t > 1.0]).max() > 2.0 * gains.boundary_layer_radps / gains.lambda_per_s


# --- wrapper ----------------------------------------------------------------------------

def test_controller_wrapper_matches_kernel_and_mirrors(cfg, rk):
    gait = cfg.gaits.get("brisk")
    ctrl = TrajectoryController(cfg.trajectory, cfg.robot, gait)
    args = (0.31, 0.05, -0.4, -0.3, 1.2)
    expected = trajectory_smc(*args, gait.amplitude_rad, gait.omega_radps,
                              kernel_params(cfg.trajectory), rk)
    assert tuple(ctrl(*args)) == pytest.approx(expected, rel=1e-15)
    assert ctrl(*args).hip_torque_nm == expected[0]
    # The mirrored leg tracks -theta1d.
    mirrored = TrajectoryController(cfg.trajectory, cfg.robot, gait, mirrored=True)
    out = mirrored(0.31, -0.05, 0.4, -0.3, 1.2)
    th1d = gait_reference(0.31, gait.amplitude_rad, gait.omega_radps)[0]
    assert out.theta1d_rad == pytest.approx(-th1d)
    assert out.error_rad == pytest.approx(-0.05 + th1d)


def test_controller_wrapper_rejects_bad_types(cfg):
    with pytest.raises(ValueError):
        TrajectoryController(kernel_params(cfg.trajectory), cfg.robot, cfg.gait)
    with pytest.raises(ValueError):
        TrajectoryController(cfg.trajectory, cfg.robot, (0.3, math.pi))
