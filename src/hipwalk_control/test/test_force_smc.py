"""Force SMC (eqs 30-38) on the reduced-order model it assumes and on a more realistic plant.

The plants here are small local integrators (the full plant is hipwalk_sim's):
the piston motion x(t) is prescribed, the chamber pressures are integrated.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from hipwalk_control.core import force_smc as fsmc
from hipwalk_control.core import pneumatics as pn
from hipwalk_control.core.kernel import kernel, rk4_integrator
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import kernel_params
from source_tree import CONFIG_DIR

# Prescribed piston motion: x = X0 + XA sin(XW t) (a slow gait-like stroke).
X0, XA, XW = 0.05, 0.01, 2.0 * math.pi * 0.5


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG_DIR)


@pytest.fixture(scope="module")
def act(cfg):
    return kernel_params(cfg.actuator)


@pytest.fixture(scope="module")
def gains(cfg):
    return kernel_params(cfg.force)


def _plant_sdot(p1, p2, x, dx, ddx, dfd, spool, act):
    """s' of the reduced-order plant, assembled from the pneumatics module only."""
    dp1, dp2 = pn.reduced_chamber_rates(p1, p2, x, dx, spool, act)
    return (act.piston_area_m2 * dp1 - act.annulus_area_m2 * dp2
            - act.viscous_friction_nspm * ddx - dfd)


# --- instantaneous law ------------------------------------------------------------

def test_sliding_condition_holds_where_area_not_saturated(act, gains):
    rng = np.random.default_rng(7)
    ps, pa, amax = act.supply_pressure_pa, act.ambient_pressure_pa, act.valve_max_area_m2
    kv, phi = gains.kv_npers, gains.boundary_layer_n
    unsaturated = saturated = 0
    for _ in range(3000):
        p1, p2 = rng.uniform(1.05 * pa, 0.97 * ps, 2)
        x = rng.uniform(0.005, 0.095)
        dx, ddx = rng.uniform(-0.15, 0.15), rng.uniform(-3.0, 3.0)
        fd = rng.uniform(-60.0, 60.0)
        dfd = rng.uniform(-3000.0, 3000.0)
        area, s, force, _ = fsmc.force_smc_area(p1, p2, x, dx, ddx, fd, dfd, gains, act)
        spool, current, s2, force2 = fsmc.force_smc(p1, p2, x, dx, ddx, fd, dfd, gains, act)
        assert (s2, force2) == (s, force)
        assert s == pytest.approx(pn.actuator_force(p1, p2, act)
                                  - act.viscous_friction_nspm * dx - fd, abs=1e-12)
        a_open, b_open = pn.valve_areas(spool, act)
        assert a_open == 0.0 or b_open == 0.0          # never both paths
        assert abs(area) <= amax
        assert pn.spool_from_current(current, act) == pytest.approx(spool, abs=1e-15)
        target = -kv * min(1.0, max(-1.0, s / phi))
        sdot = _plant_sdot(p1, p2, x, dx, ddx, dfd, spool, act)
        sdot_closed = _plant_sdot(p1, p2, x, dx, ddx, dfd, 0.0, act)
        if abs(area) < amax * (1.0 - 1e-9):
            unsaturated += 1
            assert sdot == pytest.approx(target, rel=1e-9, abs=1e-6)
        else:
            saturated += 1
            # Saturated: full opening on the right path, so s' moves towards the target
            # but does not reach it.
            assert abs(sdot - target) < abs(sdot_closed - target)
            assert np.sign(sdot - sdot_closed) == np.sign(target - sdot_closed)
    assert unsaturated > 1000 and saturated > 20


def test_branch_follows_required_rate_not_sign_of_s(act, gains):
    # Inside the layer with s < 0 (force too low) but F_d falling fast: the paper's rule
    # (s < 0 -> fill chamber 1) would need a negative area; the valve must vent chamber 1.
    p1, p2, x = 3.0e5, 2.0e5, 0.05
    fd = pn.actuator_force(p1, p2, act) + 0.2 * gains.boundary_layer_n   # s = -0.2 Phi
    area, s, _, required = fsmc.force_smc_area(p1, p2, x, 0.0, 0.0, fd, -2000.0, gains, act)
    assert s < 0.0 and required < 0.0 and area < 0.0
    spool, _, _, _ = fsmc.force_smc(p1, p2, x, 0.0, 0.0, fd, -2000.0, gains, act)
    assert spool < -act.spool_overlap_m
    assert _plant_sdot(p1, p2, x, 0.0, 0.0, -2000.0, spool, act) == pytest.approx(
        -gains.kv_npers * s / gains.boundary_layer_n, rel=1e-9)
    # Far outside the layer the sign of s decides, as in the paper.
    area, s, _, _ = fsmc.force_smc_area(p1, p2, x, 0.0, 0.0, fd + 50.0, 0.0, gains, act)
    assert s < 0.0 and area > 0.0
    area, s, _, _ = fsmc.force_smc_area(p1, p2, x, 0.0, 0.0, fd - 50.0, 0.0, gains, act)
    assert s > 0.0 and area < 0.0


def test_wrapper_matches_kernel(cfg, act, gains):
    ctrl = fsmc.ForceController(cfg.force, cfg.actuator)
    out = ctrl(3e5, 2.2e5, 0.04, 0.02, 0.1, 15.0, 30.0)
    assert tuple(out) == fsmc.force_smc(3e5, 2.2e5, 0.04, 0.02, 0.1, 15.0, 30.0, gains, act)
    lo = act.valve_current_center_a - act.valve_current_span_a
    hi = act.valve_current_center_a + act.valve_current_span_a
    assert lo <= out.valve_current_a <= hi


# --- closed loop on the reduced-order model -------------------------------------------

@kernel
def _reduced_rhs(t, p1, p2, fd_bias, fd_amp, fd_omega, gains, act):
    x = X0 + XA * math.sin(XW * t)
    dx = XA * XW * math.cos(XW * t)
    ddx = -XA * XW * XW * math.sin(XW * t)
    fd = fd_bias + fd_amp * math.sin(fd_omega * t)
    dfd = fd_amp * fd_omega * math.cos(fd_omega * t)
    area, s, _, _ = fsmc.force_smc_area(p1, p2, x, dx, ddx, fd, dfd, gains, act)
    # The valve area is applied instantly (spool_from_area o valve_areas is the identity).
    dp1, dp2 = pn.reduced_chamber_rates(p1, p2, x, dx, pn.spool_from_area(area, act), act)
    return dp1, dp2, area, s


@kernel
def _reduced_rates(x, t, params):
    # The chamber pressures' rates (the state (P1, P2); the input is the stage time).
    rates = _reduced_rhs(t, x[0], x[1], *params)
    return rates[0], rates[1]


_reduced_step = rk4_integrator(_reduced_rates)


@kernel
def _simulate_reduced(p1, p2, duration, h, fd_bias, fd_amp, fd_omega, gains, act):
    """RK4 with the controller evaluated continuously (inside every stage)."""
    n = int(round(duration / h))
    s_hist = np.empty(n + 1)
    area_hist = np.empty(n + 1)
    params = (fd_bias, fd_amp, fd_omega, gains, act)
    x = (p1, p2)
    t = 0.0
    for i in range(n + 1):
        k1 = _reduced_rhs(t, x[0], x[1], fd_bias, fd_amp, fd_omega, gains, act)
        s_hist[i] = k1[3]
        area_hist[i] = k1[2]
        if i == n:
            break
        x = _reduced_step(x, t, t + h / 2, t + h, params, h)
        t += h
    return s_hist, area_hist


def _p1_for(s0, p2, fd, act):
    """Chamber-1 pressure giving s = s0 at t = 0 (x' = XA XW at t = 0)."""
    rhs = (s0 + fd + act.viscous_friction_nspm * XA * XW + p2 * act.annulus_area_m2
           + act.ambient_pressure_pa * act.rod_area_m2)
    return rhs / act.piston_area_m2


def test_reaching_then_boundary_layer_decay(act, gains):
    # s' = -Kv sat(s/Phi): from s0 = -40 N, s rises at Kv until -Phi, then decays
    # like exp(-Kv t / Phi). Constant F_d, moving piston.
    kv, phi = gains.kv_npers, gains.boundary_layer_n
    s0, fd, p2, h = -40.0, 20.0, 3.0e5, 1e-5
    s_hist, area_hist = _simulate_reduced(_p1_for(s0, p2, fd, act), p2, 0.08, h,
                                          fd, 0.0, 1.0, gains, act)
    t = np.arange(len(s_hist)) * h
    t1 = (abs(s0) - phi) / kv
    expected = np.where(t < t1, s0 + kv * t, -phi * np.exp(-(kv / phi) * (t - t1)))
    assert s_hist[0] == pytest.approx(s0, abs=1e-9)
    assert np.max(np.abs(area_hist)) < act.valve_max_area_m2   # the law is not saturated
    assert np.max(np.abs(s_hist - expected)) < 1e-4            # N
    assert abs(s_hist[-1]) < 1e-3


def test_tracks_sinusoidal_force_on_reduced_model(act, gains):
    # F_d = 20 + 20 sin(2 pi 5 t) N, starting 5 N off; after one period |s| < 1 mN.
    f_hz, h = 5.0, 1e-5
    p2 = 2.5e5
    s_hist, area_hist = _simulate_reduced(_p1_for(5.0, p2, 20.0, act), p2, 3.0 / f_hz, h,
                                          20.0, 20.0, 2 * math.pi * f_hz, gains, act)
    tail = s_hist[int(round(1.0 / f_hz / h)):]
    assert abs(s_hist[0] - 5.0) < 1e-9
    assert np.max(np.abs(tail)) < 1e-3
    assert np.max(np.abs(area_hist)) < act.valve_max_area_m2


# --- a more realistic plant -------------------------------------------------------

@kernel
def _simulate_realistic(f_hz, periods, amp, bias, h, delay_steps, spool_dynamics, gains, act):
    """Heun integration; controller at 1 kHz with zero-order hold; optional 2nd-order
    spool (spool_natural_freq_hz, spool_damping_ratio); valve area reaching the chambers
    delay_steps * h late (tube transport delay). Returns s(t) sampled every step."""
    wn = 2.0 * math.pi * act.spool_natural_freq_hz
    zeta = act.spool_damping_ratio
    omega = 2.0 * math.pi * f_hz
    n = int(round(periods / f_hz / h))
    hold = int(round(1e-3 / h))
    p2 = 2.5e5
    p1 = ((bias + act.viscous_friction_nspm * XA * XW + p2 * act.annulus_area_m2
           + act.ambient_pressure_pa * act.rod_area_m2) / act.piston_area_m2)
    u = 0.0
    du = 0.0
    u_cmd = 0.0
    spool_hist = np.zeros(n + 2)   # spool position at each step, for the delay
    s_hist = np.empty(n)
    for k in range(n):
        t = k * h
        x = X0 + XA * math.sin(XW * t)
        dx = XA * XW * math.cos(XW * t)
        ddx = -XA * XW * XW * math.sin(XW * t)
        fd = bias + amp * math.sin(omega * t)
        dfd = amp * omega * math.cos(omega * t)
        if k % hold == 0:
            u_cmd, _, _, _ = fsmc.force_smc(p1, p2, x, dx, ddx, fd, dfd, gains, act)
        s_hist[k] = pn.actuator_force(p1, p2, act) - act.viscous_friction_nspm * dx - fd
        if not spool_dynamics:
            u = u_cmd
        spool_hist[k] = u
        u_now = spool_hist[k - delay_steps] if k >= delay_steps else 0.0
        d1, d2 = pn.reduced_chamber_rates(p1, p2, x, dx, u_now, act)
        ddu = wn * wn * (u_cmd - u) - 2.0 * zeta * wn * du
        # predictor
        p1e = p1 + h * d1
        p2e = p2 + h * d2
        ue = u + h * du
        due = du + h * ddu
        t1 = t + h
        x1 = X0 + XA * math.sin(XW * t1)
        dx1 = XA * XW * math.cos(XW * t1)
        if delay_steps == 0:
            u_next = ue if spool_dynamics else u_cmd
        else:
            u_next = spool_hist[k + 1 - delay_steps] if k + 1 >= delay_steps else 0.0
        e1, e2 = pn.reduced_chamber_rates(p1e, p2e, x1, dx1, u_next, act)
        ddue = wn * wn * (u_cmd - ue) - 2.0 * zeta * wn * due
        p1 += 0.5 * h * (d1 + e1)
        p2 += 0.5 * h * (d2 + e2)
        if spool_dynamics:
            u += 0.5 * h * (du + due)
            du += 0.5 * h * (ddu + ddue)
    return s_hist


def _rms_last_period(s_hist, periods):
    n = len(s_hist)
    return float(np.sqrt(np.mean(s_hist[n - n // periods:] ** 2)))


def test_force_error_grows_with_frequency_on_realistic_plant(act, gains):
    h = 2e-5
    delay_steps = int(round(pn.tube_delay_s(act) / h))
    assert delay_steps >= 40   # ~0.87 ms of tube delay is really simulated
    runs = {1.0: 2, 5.0: 4, 10.0: 4, 25.0: 6}   # frequency (Hz): periods
    err = {f: _rms_last_period(_simulate_realistic(f, p, 20.0, 20.0, h, delay_steps, True,
                                                   gains, act), p)
           for f, p in runs.items()}
    freqs = sorted(err)
    assert all(err[a] < err[b] for a, b in zip(freqs, freqs[1:])), err
    assert err[1.0] < 0.1          # N rms: slow forces track closely
    assert err[25.0] > 2.0         # N rms: 25 Hz is where the paper warns
    assert err[25.0] > 4.0 * err[10.0]
    # The reduced model with the same 1 kHz hold tracks 25 Hz far better: the error comes
    # from the spool and tube dynamics the controller neglects.
    ideal = _rms_last_period(_simulate_realistic(25.0, 6, 20.0, 20.0, h, 0, False, gains, act), 6)
    assert ideal < 0.25 * err[25.0]


def test_force_step_flags_the_valve_saturated_exactly_when_the_area_was_clipped(cfg, act, gains):
    # The node's force step (cascade.force_step) reports valve_saturated: the spool at
    # +-spool_max_m, i.e. force_smc_area clipped the area at valve_max_area_m2.
    from hipwalk_control.core.cascade import ForceParams, SensorSample, force_step
    from hipwalk_control.core.estimator import new_estimator_state
    from hipwalk_control.core.geometry import piston_position

    ek = kernel_params(cfg.estimator)
    x = piston_position(0.0, act)
    seen = {True: 0, False: 0}
    for torque_nm in np.linspace(-12.0, 12.0, 49):
        state = new_estimator_state()
        for step_torque_nm in (0.0, float(torque_nm), float(torque_nm)):  # a step: F_d' large
            out = force_step(state, step_torque_nm, SensorSample(x, -0.1, 3.0e5, 3.0e5), 1e-3,
                             ForceParams(gains, ek, act, math.inf))
            spool, valve_saturated = out[0], out[8]
            assert valve_saturated == (abs(spool) == act.spool_max_m)
            assert abs(spool) <= act.spool_max_m
            seen[bool(valve_saturated)] += 1
    assert seen[True] > 5 and seen[False] > 5   # large demands open fully, small ones do not
