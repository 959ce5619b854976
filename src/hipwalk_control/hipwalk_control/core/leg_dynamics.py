"""Two-link leg dynamics: M(q) q'' + C(q, q') q' + G(q) = (hip torque, knee torque).

q = (theta1, theta2): theta1 is the upper-leg angle from the downward
vertical (positive forward), theta2 the knee angle relative to the upper leg
(flexion negative). The hip is fixed; the model parameters are Table 1 of the
paper (``RobotParams``). Two variants, selected by the integer ``model``:

``PHYSICAL_MODEL`` (0)
    The knee sits at distance l1 from the hip, at (l1 sin theta1, -l1 cos theta1).
    These are the formulas of docs/MODEL.md §2.

``PAPER_MODEL`` (1)
    The paper's eqs (3)-(14): their Lagrangian is that of a leg whose knee sits
    at (l1 sin theta1, -l2 cos theta1), i.e. l2 where l1 belongs in the knee's
    vertical coordinate. The printed typos are corrected (I2 added to M11 and
    M12, cos(theta2) for cos(theta1) in M12, M22 = I2 + m2 lc2^2, the factor
    theta1' of C21 and theta1' + theta2' in C12) but the kinematics are kept,
    and C is derived from that M by the Christoffel symbols, so M' - 2C is
    skew-symmetric and the unforced leg conserves the energy of
    :func:`leg_energy`. With l1 = l2 both variants coincide; with Table 1
    (l1 = 0.408 m, l2 = 0.4195 m) they differ by a few percent. It is kept to
    show what the slip costs; the plant uses the physical model.

Paper-variant coefficients (derived by hand from the kinematics above and
checked numerically in the tests):

    a = m2 (l1^2 - l2^2)/2,  b = m2 lc2 (l1 + l2),  d = m2 lc2 (l1 - l2)
    M11 = I1 + I2 + m1 lc1^2 + m2 ((l1^2 + l2^2)/2 + lc2^2)
          + a cos 2th1 + b cos th2 + d cos(2th1 + th2)
    M12 = I2 + m2 lc2^2 + (b cos th2 + d cos(2th1 + th2))/2,  M22 = I2 + m2 lc2^2
    C11 = -(a sin 2th1 + d sin(2th1 + th2)) th1' - (b sin th2 + d sin(2th1 + th2)) th2'/2
    C12 = -(b sin th2 + d sin(2th1 + th2)) (th1' + th2')/2
    C21 =  (b sin th2 - d sin(2th1 + th2)) th1'/2,  C22 = 0
    G1  = g (m1 lc1 + m2 l2) sin th1 + g m2 lc2 sin(th1 + th2),  G2 = g m2 lc2 sin(th1 + th2)

All functions here are numba kernels (``@kernel``): scalar floats in, tuples
of floats out; ``robot`` is ``params.kernel_params(RobotParams)``.
Potential energy is measured from the hip height (zero with the leg
horizontal), so it is negative with the leg hanging.
"""
from __future__ import annotations

import math

from hipwalk_control.core.kernel import kernel
from hipwalk_control.core.params import LEG_MODEL_IDS

#: Leg model ids (``TrajectoryGains.leg_model`` encoded by ``kernel_params``).
PHYSICAL_MODEL: int = LEG_MODEL_IDS["physical"]
PAPER_MODEL: int = LEG_MODEL_IDS["paper"]


@kernel
def _check_model(model: int) -> None:
    if model != PHYSICAL_MODEL and model != PAPER_MODEL:
        raise ValueError("unknown leg model id (expected 0 = physical or 1 = paper)")


@kernel
def mass_matrix(theta1: float, theta2: float, robot, model: int) -> tuple:
    """Inertia matrix M(q) of the leg (symmetric, so three entries).

    Parameters
    ----------
    theta1, theta2 : float
        Hip and knee angles (rad).
    robot : RobotParamsK
        ``kernel_params(RobotParams)``.
    model : int
        0 = physical, 1 = paper variant.

    Returns
    -------
    (m11, m12, m22) : tuple of float
        kg m^2; m21 = m12.
    """
    _check_model(model)
    l1 = robot.upper_length_m
    l2 = robot.lower_length_m
    m1 = robot.upper_mass_kg
    m2 = robot.lower_mass_kg
    lc1 = robot.upper_com_m
    lc2 = robot.lower_com_m
    i1 = robot.upper_inertia_kgm2
    i2 = robot.lower_inertia_kgm2
    m22 = i2 + m2 * lc2 * lc2
    if model == PHYSICAL_MODEL:
        c2 = math.cos(theta2)
        m11 = i1 + i2 + m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2)
        m12 = i2 + m2 * (lc2 * lc2 + l1 * lc2 * c2)
        return m11, m12, m22
    a = 0.5 * m2 * (l1 * l1 - l2 * l2)
    b = m2 * lc2 * (l1 + l2)
    d = m2 * lc2 * (l1 - l2)
    c2 = math.cos(theta2)
    c21 = math.cos(2.0 * theta1 + theta2)
    m11 = (i1 + i2 + m1 * lc1 * lc1 + m2 * (0.5 * (l1 * l1 + l2 * l2) + lc2 * lc2)
           + a * math.cos(2.0 * theta1) + b * c2 + d * c21)
    m12 = i2 + m2 * lc2 * lc2 + 0.5 * (b * c2 + d * c21)
    return m11, m12, m22


@kernel
def coriolis_matrix(theta1: float, theta2: float, dtheta1: float, dtheta2: float,
                    robot, model: int) -> tuple:
    """Coriolis/centrifugal matrix C(q, q') (Christoffel form, M' - 2C skew-symmetric).

    Parameters
    ----------
    theta1, theta2 : float
        Angles (rad).
    dtheta1, dtheta2 : float
        Angular velocities (rad/s).
    robot : RobotParamsK
    model : int
        0 = physical, 1 = paper variant.

    Returns
    -------
    (c11, c12, c21, c22) : tuple of float
        kg m^2/s; C q' is the velocity torque (N m).
    """
    _check_model(model)
    l1 = robot.upper_length_m
    l2 = robot.lower_length_m
    m2 = robot.lower_mass_kg
    lc2 = robot.lower_com_m
    if model == PHYSICAL_MODEL:
        h = m2 * l1 * lc2 * math.sin(theta2)
        return -h * dtheta2, -h * (dtheta1 + dtheta2), h * dtheta1, 0.0
    a = 0.5 * m2 * (l1 * l1 - l2 * l2)
    b = m2 * lc2 * (l1 + l2)
    d = m2 * lc2 * (l1 - l2)
    s2 = math.sin(theta2)
    s21 = math.sin(2.0 * theta1 + theta2)
    c11 = -(a * math.sin(2.0 * theta1) + d * s21) * dtheta1 - 0.5 * (b * s2 + d * s21) * dtheta2
    c12 = -0.5 * (b * s2 + d * s21) * (dtheta1 + dtheta2)
    c21 = 0.5 * (b * s2 - d * s21) * dtheta1
    return c11, c12, c21, 0.0


@kernel
def gravity_vector(theta1: float, theta2: float, robot, model: int) -> tuple:
    """Gravity torques G(q) = dV/dq (N m).

    Parameters
    ----------
    theta1, theta2 : float
        Angles (rad).
    robot : RobotParamsK
    model : int
        0 = physical, 1 = paper variant (knee height l2 cos theta1).

    Returns
    -------
    (g1, g2) : tuple of float
        N m.
    """
    _check_model(model)
    g = robot.gravity_mps2
    m2 = robot.lower_mass_kg
    # The paper's slip: the knee's height uses l2 instead of l1.
    knee_height_m = robot.upper_length_m if model == PHYSICAL_MODEL else robot.lower_length_m
    g2 = g * m2 * robot.lower_com_m * math.sin(theta1 + theta2)
    g1 = g * (robot.upper_mass_kg * robot.upper_com_m + m2 * knee_height_m) * math.sin(theta1) + g2
    return g1, g2


@kernel
def reduced_model(theta1: float, theta2: float, dtheta1: float, dtheta2: float,
                  robot, model: int) -> tuple:
    """Underactuated hip model (eqs 15-18): m_red th1'' + c_red th1' + g_red = tau.

    The knee row (knee torque zero) is solved for theta2'' and substituted
    into the hip row.

    Parameters
    ----------
    theta1, theta2 : float
        Angles (rad).
    dtheta1, dtheta2 : float
        Angular velocities (rad/s).
    robot : RobotParamsK
    model : int
        0 = physical, 1 = paper variant.

    Returns
    -------
    (m_red, c_red, g_red) : tuple of float
        m_red = M11 - M12^2/M22 (kg m^2); c_red = C11 - M12 C21/M22
        (kg m^2/s, multiplies theta1'); g_red = G1 - M12 G2/M22
        + (C12 - M12 C22/M22) theta2' (N m, holds the theta2' term as eq 18).
    """
    m11, m12, m22 = mass_matrix(theta1, theta2, robot, model)
    c11, c12, c21, c22 = coriolis_matrix(theta1, theta2, dtheta1, dtheta2, robot, model)
    g1, g2 = gravity_vector(theta1, theta2, robot, model)
    ratio = m12 / m22
    m_red = m11 - ratio * m12
    c_red = c11 - ratio * c21
    g_red = g1 - ratio * g2 + (c12 - ratio * c22) * dtheta2
    return m_red, c_red, g_red


@kernel
def forward_dynamics(theta1: float, theta2: float, dtheta1: float, dtheta2: float,
                     hip_torque_nm: float, knee_torque_nm: float, robot, model: int) -> tuple:
    """Accelerations q'' = M^-1 (tau - C q' - G), 2x2 solved in closed form.

    Parameters
    ----------
    theta1, theta2 : float
        Angles (rad).
    dtheta1, dtheta2 : float
        Angular velocities (rad/s).
    hip_torque_nm : float
        Actuator torque at the hip (N m, enters the theta1 row).
    knee_torque_nm : float
        External torque on the knee joint, e.g. the knee stop (N m, theta2 row).
    robot : RobotParamsK
    model : int
        0 = physical, 1 = paper variant.

    Returns
    -------
    (ddtheta1, ddtheta2) : tuple of float
        rad/s^2.
    """
    m11, m12, m22 = mass_matrix(theta1, theta2, robot, model)
    c11, c12, c21, c22 = coriolis_matrix(theta1, theta2, dtheta1, dtheta2, robot, model)
    g1, g2 = gravity_vector(theta1, theta2, robot, model)
    r1 = hip_torque_nm - c11 * dtheta1 - c12 * dtheta2 - g1
    r2 = knee_torque_nm - c21 * dtheta1 - c22 * dtheta2 - g2
    # det > 0: M is positive definite for positive inertias (kinetic energy).
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@kernel
def leg_energy(theta1: float, theta2: float, dtheta1: float, dtheta2: float,
               robot, model: int) -> tuple:
    """Kinetic and potential energy of the leg, consistent with the model's kinematics.

    Parameters
    ----------
    theta1, theta2 : float
        Angles (rad).
    dtheta1, dtheta2 : float
        Angular velocities (rad/s).
    robot : RobotParamsK
    model : int
        0 = physical, 1 = paper variant.

    Returns
    -------
    (kinetic_j, potential_j) : tuple of float
        J; kinetic = q'^T M q' / 2, potential from the hip height (so that
        G = dV/dq).
    """
    m11, m12, m22 = mass_matrix(theta1, theta2, robot, model)
    kinetic = 0.5 * (m11 * dtheta1 * dtheta1 + 2.0 * m12 * dtheta1 * dtheta2
                     + m22 * dtheta2 * dtheta2)
    g = robot.gravity_mps2
    m2 = robot.lower_mass_kg
    knee_height_m = robot.upper_length_m if model == PHYSICAL_MODEL else robot.lower_length_m
    potential = -g * ((robot.upper_mass_kg * robot.upper_com_m + m2 * knee_height_m) * math.cos(theta1)
                      + m2 * robot.lower_com_m * math.cos(theta1 + theta2))
    return kinetic, potential
