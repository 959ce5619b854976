"""Leg dynamics (physical and paper variants) against independent analytic facts.

The reference quantities are computed here from the kinematics of each
variant (centre-of-mass positions), not from the formulas of leg_dynamics.py:
M = sum m J^T J + rotational inertia, G = dV/dq, C q' = M' q' - (1/2) d(q'^T M q')/dq.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from hipwalk_control.core import leg_dynamics as ld
from hipwalk_control.core.config import load_config
from hipwalk_control.core.kernel import rk4_integrator
from hipwalk_control.core.params import kernel_params, replace
from source_tree import CONFIG_DIR

MODELS = (ld.PHYSICAL_MODEL, ld.PAPER_MODEL)
# Working range of the leg (theta1, theta2), rad.
THETA1_RANGE = (-0.6, 0.6)
THETA2_RANGE = (-2.5, 0.2)


@pytest.fixture(scope="module")
def robot():
    return load_config(CONFIG_DIR).robot


@pytest.fixture(scope="module")
def rk(robot):
    return kernel_params(robot)


def random_states(n: int, seed: int, velocity_radps: float = 4.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([
        rng.uniform(*THETA1_RANGE, n), rng.uniform(*THETA2_RANGE, n),
        rng.uniform(-velocity_radps, velocity_radps, n), rng.uniform(-velocity_radps, velocity_radps, n),
    ])


# --- independent reference: kinematics of each variant ----------------------

def com_positions(theta1, theta2, robot, model):
    """(x1, y1, x2, y2) of the two centres of mass, hip at the origin, y up."""
    knee_vertical = robot.upper_length_m if model == ld.PHYSICAL_MODEL else robot.lower_length_m
    x1, y1 = robot.upper_com_m * math.sin(theta1), -robot.upper_com_m * math.cos(theta1)
    xk, yk = robot.upper_length_m * math.sin(theta1), -knee_vertical * math.cos(theta1)
    x2 = xk + robot.lower_com_m * math.sin(theta1 + theta2)
    y2 = yk - robot.lower_com_m * math.cos(theta1 + theta2)
    return np.array([x1, y1, x2, y2])


def com_jacobian(theta1, theta2, robot, model, h=1e-6):
    """d(x1, y1, x2, y2)/d(theta1, theta2) by central differences (4x2)."""
    cols = []
    for dq in ((h, 0.0), (0.0, h)):
        plus = com_positions(theta1 + dq[0], theta2 + dq[1], robot, model)
        minus = com_positions(theta1 - dq[0], theta2 - dq[1], robot, model)
        cols.append((plus - minus) / (2.0 * h))
    return np.column_stack(cols)


def reference_mass_matrix(theta1, theta2, robot, model):
    jac = com_jacobian(theta1, theta2, robot, model)
    masses = np.diag([robot.upper_mass_kg] * 2 + [robot.lower_mass_kg] * 2)
    rotation = (robot.upper_inertia_kgm2 * np.array([[1.0, 0.0], [0.0, 0.0]])
                + robot.lower_inertia_kgm2 * np.ones((2, 2)))  # lower link turns at th1' + th2'
    return jac.T @ masses @ jac + rotation


def reference_potential(theta1, theta2, robot, model):
    _, y1, _, y2 = com_positions(theta1, theta2, robot, model)
    return robot.gravity_mps2 * (robot.upper_mass_kg * y1 + robot.lower_mass_kg * y2)


def matrix(entries):
    m11, m12, m22 = entries
    return np.array([[m11, m12], [m12, m22]])


def mass(q, rk, model):
    return matrix(ld.mass_matrix(q[0], q[1], rk, model))


def coriolis(x, rk, model):
    return np.array(ld.coriolis_matrix(x[0], x[1], x[2], x[3], rk, model)).reshape(2, 2)


def rk4_step(x, dt, torques, rk, model, dynamics=None):
    dynamics = dynamics or ld.forward_dynamics

    def f(state, u, _params):
        a1, a2 = dynamics(state[0], state[1], state[2], state[3], u[0], u[1], rk, model)
        return np.array([state[2], state[3], a1, a2])

    return rk4_integrator(f)(x, torques, torques, torques, None, dt)


def total_energy(x, rk, model):
    kinetic, potential = ld.leg_energy(x[0], x[1], x[2], x[3], rk, model)
    return kinetic + potential


# --- M, G, C against the kinematics -------------------------------------------

@pytest.mark.parametrize("model", MODELS)
def test_mass_matrix_matches_kinematics(robot, rk, model):
    for x in random_states(50, seed=1):
        expected = reference_mass_matrix(x[0], x[1], robot, model)
        np.testing.assert_allclose(mass(x, rk, model), expected, rtol=1e-7, atol=1e-10)


@pytest.mark.parametrize("model", MODELS)
def test_energy_matches_kinematics_and_gravity_is_its_gradient(robot, rk, model):
    h = 1e-6
    for x in random_states(50, seed=2):
        kinetic, potential = ld.leg_energy(x[0], x[1], x[2], x[3], rk, model)
        # Kinetic energy from the centre-of-mass velocities and link rates.
        v = com_jacobian(x[0], x[1], robot, model) @ x[2:]
        expected_kinetic = 0.5 * (robot.upper_mass_kg * (v[0] ** 2 + v[1] ** 2)
                                  + robot.lower_mass_kg * (v[2] ** 2 + v[3] ** 2)
                                  + robot.upper_inertia_kgm2 * x[2] ** 2
                                  + robot.lower_inertia_kgm2 * (x[2] + x[3]) ** 2)
        assert kinetic == pytest.approx(expected_kinetic, rel=1e-7, abs=1e-12)
        assert potential == pytest.approx(reference_potential(x[0], x[1], robot, model), rel=1e-12)
        dv1 = (reference_potential(x[0] + h, x[1], robot, model)
               - reference_potential(x[0] - h, x[1], robot, model)) / (2 * h)
        dv2 = (reference_potential(x[0], x[1] + h, robot, model)
               - reference_potential(x[0], x[1] - h, robot, model)) / (2 * h)
        g1, g2 = ld.gravity_vector(x[0], x[1], rk, model)
        assert g1 == pytest.approx(dv1, abs=1e-7)
        assert g2 == pytest.approx(dv2, abs=1e-7)


@pytest.mark.parametrize("model", MODELS)
def test_coriolis_vector_follows_from_mass_matrix(rk, model):
    """C q' = M' q' - (1/2) d(q'^T M q')/dq (Lagrange), derivatives by differences of M."""
    h = 1e-6
    for x in random_states(100, seed=3):
        q, dq = x[:2], x[2:]
        mdot = (mass(q + h * dq, rk, model) - mass(q - h * dq, rk, model)) / (2 * h)
        grad = np.array([
            dq @ (mass(q + h * e, rk, model) - mass(q - h * e, rk, model)) @ dq / (2 * h)
            for e in np.eye(2)
        ])
        expected = mdot @ dq - 0.5 * grad
        np.testing.assert_allclose(coriolis(x, rk, model) @ dq, expected, atol=1e-8)


@pytest.mark.parametrize("model", MODELS)
def test_mdot_minus_2c_is_skew_symmetric(rk, model):
    h = 1e-6
    worst = 0.0
    for x in random_states(200, seed=4, velocity_radps=6.0):
        q, dq = x[:2], x[2:]
        mdot = (mass(q + h * dq, rk, model) - mass(q - h * dq, rk, model)) / (2 * h)
        n = mdot - 2.0 * coriolis(x, rk, model)
        worst = max(worst, np.abs(n + n.T).max())
        # Not trivially zero: N itself has entries of the size of M' (tenths of kg m^2/s).
    assert worst < 1e-8


def test_printed_paper_equations_where_not_typos(robot, rk):
    """The paper variant against eqs (4)-(14) as printed, with only the listed typos corrected."""
    l1, l2 = robot.upper_length_m, robot.lower_length_m
    m1, m2 = robot.upper_mass_kg, robot.lower_mass_kg
    lc1, lc2 = robot.upper_com_m, robot.lower_com_m
    i1, i2, g = robot.upper_inertia_kgm2, robot.lower_inertia_kgm2, robot.gravity_mps2
    for t1, t2, d1, d2 in random_states(50, seed=5):
        # Eq (4), I2 added.
        m11 = i2 + 0.5 * (2 * i1 + 2 * lc1 ** 2 * m1 + l1 ** 2 * m2 + l2 ** 2 * m2 + 2 * lc2 ** 2 * m2
                          + (l1 ** 2 - l2 ** 2) * m2 * math.cos(2 * t1)
                          + 2 * (l1 + l2) * lc2 * m2 * math.cos(t2)
                          + 2 * (l1 - l2) * lc2 * m2 * math.cos(2 * t1 + t2))
        # Eq (5), cos(theta2) for cos(theta1), I2 added; eq (6) is I2 + m2 lc2^2.
        m12 = i2 + 0.5 * lc2 * m2 * (2 * lc2 + (l1 + l2) * math.cos(t2)
                                     + (l1 - l2) * math.cos(2 * t1 + t2))
        m22 = i2 + lc2 ** 2 * m2
        # Eq (8), with its brackets read as (l1 - l2)((l1 + l2) sin 2th1 + 2 lc2 sin(2th1 + th2)).
        c11 = -0.5 * m2 * ((l1 - l2) * ((l1 + l2) * math.sin(2 * t1) + 2 * lc2 * math.sin(2 * t1 + t2)) * d1
                           + lc2 * ((l1 + l2) * math.sin(t2) + (l1 - l2) * math.sin(2 * t1 + t2)) * d2)
        # Eq (9) with th1' + th2'; eq (10) with its missing factor th1'.
        c12 = -0.5 * lc2 * m2 * ((l1 + l2) * math.sin(t2) + (l1 - l2) * math.sin(2 * t1 + t2)) * (d1 + d2)
        c21 = lc2 * m2 * (-l1 * math.cos(t1 + t2) * math.sin(t1) + l2 * math.cos(t1) * math.sin(t1 + t2)) * d1
        # Eqs (13)-(14) as printed.
        g1 = g * ((lc1 * m1 + l2 * m2) * math.sin(t1) + lc2 * m2 * math.sin(t1 + t2))
        g2 = g * lc2 * m2 * math.sin(t1 + t2)
        model = ld.PAPER_MODEL
        np.testing.assert_allclose(ld.mass_matrix(t1, t2, rk, model), (m11, m12, m22), rtol=1e-12)
        np.testing.assert_allclose(ld.coriolis_matrix(t1, t2, d1, d2, rk, model), (c11, c12, c21, 0.0),
                                   rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(ld.gravity_vector(t1, t2, rk, model), (g1, g2), rtol=1e-12)


def test_mass_matrix_positive_definite_over_working_range(rk):
    for model in MODELS:
        smallest_eig, reduced = math.inf, []
        for t1 in np.linspace(*THETA1_RANGE, 25):
            for t2 in np.linspace(*THETA2_RANGE, 55):
                m = mass((t1, t2), rk, model)
                smallest_eig = min(smallest_eig, np.linalg.eigvalsh(m).min())
                reduced.append(ld.reduced_model(t1, t2, 0.0, 0.0, rk, model)[0])
                assert m[0, 0] > 0.0 and np.linalg.det(m) > 0.0
        # Table 1: lambda_min(M) ~ 0.0049 kg m^2, M~ in [0.037, 0.064] kg m^2.
        assert smallest_eig > 0.004
        assert 0.03 < min(reduced) and max(reduced) < 0.07


# --- the two variants -----------------------------------------------------------

def test_variants_agree_when_lengths_equal(robot):
    equal = kernel_params(replace(robot, lower_length_m=robot.upper_length_m))
    for x in random_states(50, seed=6):
        args = (x[0], x[1], x[2], x[3])
        for name in ("coriolis_matrix", "reduced_model", "leg_energy"):
            fn = getattr(ld, name)
            np.testing.assert_allclose(fn(*args, equal, ld.PAPER_MODEL), fn(*args, equal, ld.PHYSICAL_MODEL),
                                       rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(ld.mass_matrix(x[0], x[1], equal, ld.PAPER_MODEL),
                                   ld.mass_matrix(x[0], x[1], equal, ld.PHYSICAL_MODEL), rtol=1e-12)
        np.testing.assert_allclose(ld.gravity_vector(x[0], x[1], equal, ld.PAPER_MODEL),
                                   ld.gravity_vector(x[0], x[1], equal, ld.PHYSICAL_MODEL), rtol=1e-12)
        np.testing.assert_allclose(
            ld.forward_dynamics(*args, 0.7, -0.2, equal, ld.PAPER_MODEL),
            ld.forward_dynamics(*args, 0.7, -0.2, equal, ld.PHYSICAL_MODEL), rtol=1e-10, atol=1e-12)


def test_variants_differ_with_table_1(robot, rk):
    # Analytic: G1 differs by g m2 (l2 - l1) sin th1; G2 does not differ.
    g, m2 = robot.gravity_mps2, robot.lower_mass_kg
    dl = robot.lower_length_m - robot.upper_length_m
    assert abs(dl) > 0.01
    for t1, t2, _, _ in random_states(20, seed=7):
        gp = ld.gravity_vector(t1, t2, rk, ld.PAPER_MODEL)
        gq = ld.gravity_vector(t1, t2, rk, ld.PHYSICAL_MODEL)
        assert gp[0] - gq[0] == pytest.approx(g * m2 * dl * math.sin(t1), rel=1e-9, abs=1e-14)
        assert gp[1] == pytest.approx(gq[1], rel=1e-14)
    # "A few percent": M11 over the working range (largest, ~1.6 %, at theta1 = -0.6 rad),
    # G1 with the knee straight at theta1 = 0.3 rad (~1 %).
    worst = max(abs(ld.mass_matrix(t1, t2, rk, ld.PAPER_MODEL)[0]
                    / ld.mass_matrix(t1, t2, rk, ld.PHYSICAL_MODEL)[0] - 1.0)
                for t1 in np.linspace(*THETA1_RANGE, 13) for t2 in np.linspace(*THETA2_RANGE, 28))
    assert 0.005 < worst < 0.05
    g_phys = ld.gravity_vector(0.3, 0.0, rk, ld.PHYSICAL_MODEL)[0]
    g_paper = ld.gravity_vector(0.3, 0.0, rk, ld.PAPER_MODEL)[0]
    assert 0.005 < abs(g_paper / g_phys - 1.0) < 0.05


# --- forward dynamics and reduced model ---------------------------------------

@pytest.mark.parametrize("model", MODELS)
def test_forward_dynamics_solves_equation_of_motion(rk, model):
    rng = np.random.default_rng(8)
    for x in random_states(100, seed=8):
        tau = rng.uniform(-2.0, 2.0, 2)
        acc = np.array(ld.forward_dynamics(x[0], x[1], x[2], x[3], tau[0], tau[1], rk, model))
        residual = (mass(x, rk, model) @ acc + coriolis(x, rk, model) @ x[2:]
                    + np.array(ld.gravity_vector(x[0], x[1], rk, model)) - tau)
        assert np.abs(residual).max() < 1e-12


@pytest.mark.parametrize("model", MODELS)
def test_reduced_model_is_hip_row_with_knee_row_satisfied(rk, model):
    rng = np.random.default_rng(9)
    for x in random_states(100, seed=9):
        hip, knee = rng.uniform(-2.0, 2.0, 2)
        m_red, c_red, g_red = ld.reduced_model(x[0], x[1], x[2], x[3], rk, model)
        acc1, _ = ld.forward_dynamics(x[0], x[1], x[2], x[3], hip, 0.0, rk, model)
        assert m_red * acc1 + c_red * x[2] + g_red == pytest.approx(hip, abs=1e-12)
        # A knee torque (e.g. the knee stop) enters through the same substitution: -M12/M22 tau_knee.
        m11, m12, m22 = ld.mass_matrix(x[0], x[1], rk, model)
        acc1, _ = ld.forward_dynamics(x[0], x[1], x[2], x[3], hip, knee, rk, model)
        assert m_red * acc1 + c_red * x[2] + g_red == pytest.approx(hip - m12 / m22 * knee, abs=1e-12)


# --- energy ----------------------------------------------------------------------

INITIAL_STATES = ((0.5, -1.0, 0.0, 0.0), (-0.3, 0.2, 2.0, -3.0), (0.6, -2.5, -1.0, 4.0))
ENERGY_STEP_S = 1e-3      # RK4 step
ENERGY_DURATION_S = 3.0
ENERGY_DRIFT_BOUND = 1e-7  # measured ~2e-9; a wrong Coriolis term gives > 1e-3


def energy_drift(x0, rk, model, dynamics=None):
    """max |E(t) - E(0)| / (E(0) - E_rest) over the run (E_rest: hanging at rest)."""
    x = np.array(x0, dtype=float)
    e0 = total_energy(x, rk, model)
    excess = e0 - total_energy(np.zeros(4), rk, model)
    worst = 0.0
    for _ in range(int(round(ENERGY_DURATION_S / ENERGY_STEP_S))):
        x = rk4_step(x, ENERGY_STEP_S, (0.0, 0.0), rk, model, dynamics)
        worst = max(worst, abs(total_energy(x, rk, model) - e0))
    return worst / excess


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("x0", INITIAL_STATES)
def test_unforced_leg_conserves_energy(rk, model, x0):
    assert energy_drift(x0, rk, model) < ENERGY_DRIFT_BOUND


def test_energy_test_detects_a_wrong_coriolis_term(rk):
    """The paper variant's M and G with the physical C (no l1 - l2 terms) must not conserve energy."""

    def mixed(t1, t2, d1, d2, tau1, tau2, robot, model):
        m11, m12, m22 = ld.mass_matrix(t1, t2, robot, ld.PAPER_MODEL)
        c11, c12, c21, c22 = ld.coriolis_matrix(t1, t2, d1, d2, robot, ld.PHYSICAL_MODEL)
        g1, g2 = ld.gravity_vector(t1, t2, robot, ld.PAPER_MODEL)
        rhs = np.array([tau1 - c11 * d1 - c12 * d2 - g1, tau2 - c21 * d1 - c22 * d2 - g2])
        return tuple(np.linalg.solve([[m11, m12], [m12, m22]], rhs))

    assert energy_drift(INITIAL_STATES[2], rk, ld.PAPER_MODEL, mixed) > 100 * ENERGY_DRIFT_BOUND


@pytest.mark.parametrize("model", MODELS)
def test_work_of_constant_torques_equals_energy_change(rk, model):
    """E(T) - E(0) = tau1 (th1(T) - th1(0)) + tau2 (th2(T) - th2(0)) for constant torques."""
    tau = (0.3, -0.05)
    x = np.array(INITIAL_STATES[1])
    x0, e0 = x.copy(), total_energy(x, rk, model)
    for _ in range(2000):
        x = rk4_step(x, ENERGY_STEP_S, tau, rk, model)
    work = tau[0] * (x[0] - x0[0]) + tau[1] * (x[1] - x0[1])
    assert abs(work) > 0.01
    assert total_energy(x, rk, model) - e0 == pytest.approx(work, rel=1e-6)


def test_unknown_model_id_raises(rk):
    with pytest.raises(ValueError):
        ld.mass_matrix(0.0, 0.0, rk, 2)
    with pytest.raises(ValueError):
        ld.forward_dynamics(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, rk, -1)
