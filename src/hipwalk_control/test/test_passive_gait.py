"""Passive compass-gait limit cycle: equations, impact, fixed point, stability, reference.

Independent checks: energy conservation of the swing equations (a separate
energy function), angular momentum conservation at heel strike (world-frame
positions and velocities written out here), the slope's gravity work per
step (geometry), convergence of repeated steps (not the Jacobian), and the
fitted reference against finite differences and the integrated stride.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from hipwalk_control.core import params as P
from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR
from hipwalk_control.core import passive_gait as pg
from hipwalk_control.core.gaits import gait_kernel_args, shaped_reference


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG_DIR)


@pytest.fixture(scope="module")
def model(cfg):
    return pg.compass_model(cfg.robot, cfg.gaits.passive)


@pytest.fixture(scope="module")
def cycle(model):
    return pg.find_limit_cycle(model)


@pytest.fixture(scope="module")
def reference(cfg):
    return pg.compute_passive_reference(cfg.robot, cfg.gaits.passive)


def test_compass_legs_are_table_1_legs_with_the_knee_locked(cfg, model):
    r = cfg.robot
    mass = r.upper_mass_kg + r.lower_mass_kg
    assert model.leg_mass_kg == pytest.approx(mass)
    assert model.leg_length_m == pytest.approx(r.upper_length_m + r.lower_length_m)
    assert model.com_from_hip_m == pytest.approx(
        (r.upper_mass_kg * r.upper_com_m + r.lower_mass_kg * (r.upper_length_m + r.lower_com_m)) / mass)
    assert model.inertia_hip_kgm2 == pytest.approx(
        r.upper_inertia_kgm2 + r.upper_mass_kg * r.upper_com_m ** 2 + r.lower_inertia_kgm2
        + r.lower_mass_kg * (r.upper_length_m + r.lower_com_m) ** 2)
    assert model.slope_rad == cfg.gaits.passive.slope_rad


def test_swing_equations_conserve_energy(model, cycle):
    step = pg.integrate_step(cycle.fixed_point, model, dense=True)
    t = np.linspace(0.0, step.t_events[0][0], 200)
    energies = [sum(pg.mechanical_energy(step.sol(ti), model)) for ti in t]
    kinetic = [pg.mechanical_energy(step.sol(ti), model)[0] for ti in t]
    # Energy moves between kinetic and potential (a real check), the sum stays.
    assert np.ptp(kinetic) > 0.05
    assert np.ptp(energies) < 1e-7 * np.ptp(kinetic)


def _world_state(x, model):
    """Feet, hip and centres of mass in the world (stance foot at the origin) and their velocities."""
    qs, qw, ws, ww = x
    l, r = model.leg_length_m, model.com_from_hip_m
    hip = l * np.array([math.sin(qs), math.cos(qs)])
    v_hip = l * ws * np.array([math.cos(qs), -math.sin(qs)])
    com_stance = (l - r) * np.array([math.sin(qs), math.cos(qs)])
    v_stance = (l - r) * ws * np.array([math.cos(qs), -math.sin(qs)])
    com_swing = hip + r * np.array([math.sin(qw), -math.cos(qw)])
    v_swing = v_hip + r * ww * np.array([math.cos(qw), math.sin(qw)])
    foot = hip + l * np.array([math.sin(qw), -math.cos(qw)])
    return hip, v_hip, (com_stance, v_stance, -ws), (com_swing, v_swing, ww), foot


def _angular_momentum(x, model, about):
    hip, v_hip, (c1, v1, w1), (c2, v2, w2), _ = _world_state(x, model)
    ic = model.inertia_hip_kgm2 - model.leg_mass_kg * model.com_from_hip_m ** 2

    def cross(r, v):
        return r[0] * v[1] - r[1] * v[0]

    # Body angular rates in the world: the stance leg turns at -qs', the swing leg at qw'.
    total = model.hip_mass_kg * cross(hip - about, v_hip)
    for c, v, w in ((c1, v1, w1), (c2, v2, w2)):
        total += model.leg_mass_kg * cross(c - about, v) + ic * w
    return total


def test_heel_strike_conserves_angular_momentum(model, cycle):
    x_minus = cycle.pre_impact
    x_plus, loss = pg.heel_strike(x_minus, model)
    foot = _world_state(x_minus, model)[4]
    assert abs(foot[1] + foot[0] * math.tan(model.slope_rad)) < 1e-9  # the foot is on the slope
    # After the swap the new stance foot is the origin; express both about the same point.
    before = _angular_momentum(x_minus, model, foot)
    after_rel = _angular_momentum(x_plus, model, np.zeros(2))
    assert after_rel == pytest.approx(before, rel=1e-9)
    assert loss > 0.0
    # The new stance foot stands still: the hip moves at l qs' perpendicular to the leg.
    hip_plus, v_hip_plus = _world_state(x_plus, model)[:2]
    assert abs(hip_plus @ v_hip_plus) < 1e-9


def test_fixed_point_maps_to_itself(model, cycle):
    z = cycle.fixed_point
    assert np.max(np.abs(pg.step_map(z, model) - z)) < 1e-8
    assert cycle.residual < 1e-8
    assert z[0] < model.slope_rad  # after heel strike the stance leg is behind the normal
    assert 0.3 < cycle.step_time_s < 2.0


def test_energy_balance_per_step(model, cycle):
    """Kinetic energy lost at heel strike = gravity's work down the slope over one step."""
    m = model
    gravity_work = (m.hip_mass_kg + 2 * m.leg_mass_kg) * m.gravity_mps2 * cycle.step_length_m \
        * math.sin(m.slope_rad)
    assert cycle.kinetic_loss_j == pytest.approx(gravity_work, rel=1e-6)
    # The step length is the distance between the feet at heel strike.
    foot = _world_state(cycle.pre_impact, model)[4]
    assert cycle.step_length_m == pytest.approx(float(np.hypot(*foot)), rel=1e-9)


def test_limit_cycle_is_stable_and_repeated_steps_return_to_it(model, cycle):
    moduli = np.abs(cycle.eigenvalues)
    assert cycle.stable and np.all(moduli < 1.0)
    # Independent of the Jacobian: perturb and iterate the map.
    z = cycle.fixed_point + np.array([0.01, -0.02, 0.02])
    start = np.max(np.abs(z - cycle.fixed_point))
    for _ in range(8):
        z = pg.step_map(z, model)
    assert np.max(np.abs(z - cycle.fixed_point)) < 0.05 * start
    # The Jacobian predicts a perturbation's first step.
    dz = np.array([1e-5, 0.0, -1e-5])
    predicted = cycle.jacobian @ dz
    actual = pg.step_map(cycle.fixed_point + dz, model) - cycle.fixed_point
    assert np.max(np.abs(actual - predicted)) < 0.01 * np.max(np.abs(predicted))


def test_reference_is_the_stride_smooth_periodic_and_starts_on_the_path(cycle, reference):
    gait = reference.gait
    assert gait.name == "passive" and len(gait.fourier) % 2 == 1
    amplitude, omega, shape = gait_kernel_args(gait)
    period = 2 * math.pi / omega
    assert period == pytest.approx(2 * cycle.step_time_s)
    th0, dth0, _ = shaped_reference(0.0, amplitude, omega, shape)
    assert abs(th0) < 1e-12 and dth0 < 0.0  # like the sine gaits: leg moving back through 0
    for t in np.linspace(0.0, period, 17):
        np.testing.assert_allclose(shaped_reference(t + period, amplitude, omega, shape),
                                   shaped_reference(t, amplitude, omega, shape), atol=1e-9)
        h = 1e-5
        th_p, dth_p, _ = shaped_reference(t + h, amplitude, omega, shape)
        th_m, dth_m, _ = shaped_reference(t - h, amplitude, omega, shape)
        _, dth, ddth = shaped_reference(t, amplitude, omega, shape)
        assert dth == pytest.approx((th_p - th_m) / (2 * h), abs=1e-6)
        assert ddth == pytest.approx((dth_p - dth_m) / (2 * h), abs=1e-4)
    # Close to the integrated stride (shifted to the reference's time origin).
    t, theta = pg.stride_hip_angle(cycle, 512)
    fitted = np.array([shaped_reference(ti, amplitude, omega, shape)[0] for ti in t])
    shift = min(range(512), key=lambda k: np.sqrt(np.mean((np.roll(fitted, k) - theta) ** 2)))
    assert np.sqrt(np.mean((np.roll(fitted, shift) - theta) ** 2)) < 0.01
    assert reference.fit_rms_rad < 0.01
    # Within the hip's swing of the walker: at most the largest angle of the stride.
    assert amplitude == pytest.approx(0.5 * np.ptp(theta), rel=0.05)


def test_mirrored_leg_is_half_a_stride_later(reference):
    amplitude, omega, shape = gait_kernel_args(reference.gait)
    _, _, mirrored = gait_kernel_args(reference.gait, mirrored=True)
    half = math.pi / omega
    for t in (0.0, 0.3, 1.1):
        np.testing.assert_allclose(shaped_reference(t, amplitude, omega, mirrored),
                                   shaped_reference(t + half, amplitude, omega, shape), atol=1e-12)


def test_config_gives_the_passive_gait_and_caches_it(cfg, reference, tmp_path, monkeypatch):
    monkeypatch.setenv("HIPWALK_CACHE_DIR", str(tmp_path))
    pg.passive_reference.cache_clear()
    try:
        gait = cfg.gaits.get("passive")
        assert list(tmp_path.glob("passive_gait_*.json"))
        assert gait == reference.gait
        pg.passive_reference.cache_clear()
        assert cfg.gaits.get("passive") == reference.gait  # from the file
        selected = load_config(CONFIG_DIR, overrides={"gait.name": "passive"})
        assert selected.gait == reference.gait
        assert "gaits.passive.slope_rad" in P.flatten(selected)
    finally:
        pg.passive_reference.cache_clear()


@pytest.mark.parametrize("dotted, value, words", [
    ("gaits.passive.slope_rad", 0.0, "slope_rad must be in"),
    ("gaits.passive.hip_mass_kg", -1.0, "hip_mass_kg must be >= 0"),
    ("gaits.passive.harmonics", 0, "harmonics must be an integer"),
])
def test_invalid_passive_parameters_are_refused(dotted, value, words):
    with pytest.raises(P.ConfigError, match=words):
        load_config(CONFIG_DIR, overrides={dotted: value})
