"""Lever geometry of the hip actuator (paper Fig 7, eq 29).

A lever of length a (``lever_length_m``) is fixed to the hip at the constant
angle gamma (``lever_angle_rad``) from the downward vertical; the cylinder runs
from the lever tip to a point at distance b (``leg_attach_m``) along the upper
leg, which is at theta1 from the downward vertical (both angles positive
forward). The angle between lever and leg is gamma - theta1, so by the law of
cosines the cylinder length is

    c^2 = a^2 + b^2 - 2 a b cos(gamma - theta1)

and the piston position is x = c - ``cylinder_retracted_m`` (x = 0 fully
retracted, x = ``stroke_m`` fully extended).

Moment arm and sign convention
------------------------------
``moment_arm`` returns the paper's r = a b sin(gamma - theta1) / c. Differentiating
c^2 gives dc/dtheta1 = -r, so the piston velocity is x' = -r theta1'.

F is the force along the cylinder, **positive when it extends the cylinder**
(pushes x up), the same sign as the pneumatic force P1 A1 - P2 A2 - Pa Ar of
eq 30. Virtual work (F x' = tau theta1') then fixes

    tau = -r F,     F = -tau / r.

The paper prints eq 29 as F_d = tau c / (a b sin(gamma - theta1)), i.e. without
the minus sign; that is only true for a force counted positive in retraction
(or theta1 counted the other way in Fig 7). We keep the extension-positive F
of eq 30, because the force controller compares F_d with P1 A1 - P2 A2 - Pa Ar;
with the plus sign of the printed eq 29 the loop would push the wrong way and
the plant would not conserve energy. (Check with the cross product r_B x F of
the Fig 7 vectors: with gamma = pi/2 the lever points forward, and extending
the cylinder pushes the leg backward, tau < 0, while r > 0.)

Working branch
--------------
c depends on gamma - theta1 only through its cosine, so x does not determine
theta1 uniquely. The working branch is the half-turn on which
sigma sin(gamma - theta1) > 0, with sigma = sign(sin gamma), i.e. the branch
that contains the hanging leg theta1 = 0 (for gamma = pi/2: -pi/2 < theta1 <
pi/2). On it x is strictly monotone in theta1 (dx/dtheta1 = -r, never zero), so
:func:`theta1_from_piston` is the unique inverse; it accepts cylinder lengths
strictly between |a - b| and a + b (the dead points, where r = 0) and raises
outside. With the default geometry (a = 0.10 m, b = 0.15 m, gamma = pi/2,
c at x = 0 of 0.13 m, stroke 0.10 m) the stroke spans theta1 from about
+0.547 rad (x = 0) to about -0.748 rad (x = stroke); the gait's +-0.3 rad uses
x of about 0.024..0.073 m, with r between about 0.070 m and 0.093 m.
:func:`check_working_range` checks a range at start-up.

All functions except :func:`check_working_range` are numba kernels; ``act`` is
``params.kernel_params(ActuatorParams)``.
"""
from __future__ import annotations

import math

import numpy as np

from hipwalk_control.core.kernel import kernel
from hipwalk_control.core.params import ActuatorParams, ConfigError, kernel_params

#: A moment arm smaller than this fraction of min(a, b) counts as vanishing
#: (numerical guard against dividing by ~0, not a physical parameter).
ARM_TOLERANCE_REL: float = 1e-6


@kernel
def _arm_tolerance_m(act) -> float:
    return ARM_TOLERANCE_REL * min(act.lever_length_m, act.leg_attach_m)


@kernel
def _branch_sign(act) -> float:
    # The working branch is the one holding theta1 = 0: sign of sin(gamma).
    return 1.0 if math.sin(act.lever_angle_rad) >= 0.0 else -1.0


@kernel
def cylinder_length(theta1: float, act) -> float:
    """Cylinder length c from the law of cosines (Fig 7).

    Parameters
    ----------
    theta1 : float
        Upper-leg angle from the downward vertical (rad).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        c (m), lever tip to leg attachment point.
    """
    a = act.lever_length_m
    b = act.leg_attach_m
    c2 = a * a + b * b - 2.0 * a * b * math.cos(act.lever_angle_rad - theta1)
    # c2 can round to a tiny negative only when a == b at theta1 == gamma.
    return math.sqrt(max(c2, 0.0))


@kernel
def piston_position(theta1: float, act) -> float:
    """Piston position x = c - ``cylinder_retracted_m`` (m); 0 = fully retracted.

    Parameters
    ----------
    theta1 : float
        Upper-leg angle (rad).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        x (m). Not clipped to [0, stroke]: see :func:`check_working_range`.
    """
    return cylinder_length(theta1, act) - act.cylinder_retracted_m


@kernel
def moment_arm(theta1: float, act) -> float:
    """Signed moment arm r = a b sin(gamma - theta1) / c (m), as in eq 29.

    tau = -r F for an extension-positive cylinder force F (module docstring);
    x' = -r theta1'.

    Parameters
    ----------
    theta1 : float
        Upper-leg angle (rad).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        r (m); positive on the working branch when sin(gamma) > 0.

    Raises
    ------
    ValueError
        If the cylinder length is zero (a == b and theta1 == gamma).
    """
    c = cylinder_length(theta1, act)
    if c <= 0.0:
        raise ValueError("cylinder length is zero: lever tip and attachment point coincide")
    return act.lever_length_m * act.leg_attach_m * math.sin(act.lever_angle_rad - theta1) / c


@kernel
def moment_arm_derivative(theta1: float, act) -> float:
    """d r / d theta1 (m/rad), for the rate of the desired force.

    With phi = gamma - theta1: dr/dtheta1 = -a b (cos phi / c - a b sin^2 phi / c^3).

    Parameters
    ----------
    theta1 : float
        Upper-leg angle (rad).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        dr/dtheta1 (m/rad).
    """
    c = cylinder_length(theta1, act)
    if c <= 0.0:
        raise ValueError("cylinder length is zero: lever tip and attachment point coincide")
    ab = act.lever_length_m * act.leg_attach_m
    phi = act.lever_angle_rad - theta1
    sin_phi = math.sin(phi)
    return -ab * (math.cos(phi) / c - ab * sin_phi * sin_phi / (c * c * c))


@kernel
def torque_from_force(force_n: float, theta1: float, act) -> float:
    """Hip torque of an extension-positive cylinder force: tau = -r F (N m).

    Parameters
    ----------
    force_n : float
        Net force along the cylinder (N), positive extending it.
    theta1 : float
        Upper-leg angle (rad).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        tau (N m) about the hip, positive forward (same sense as theta1).
    """
    return -moment_arm(theta1, act) * force_n


@kernel
def force_from_torque(tau_nm: float, theta1: float, act) -> float:
    """Cylinder force that produces the hip torque tau (eq 29, sign of eq 30): F = -tau / r.

    Parameters
    ----------
    tau_nm : float
        Desired hip torque (N m), positive forward.
    theta1 : float
        Upper-leg angle (rad).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        F (N), positive extending the cylinder.

    Raises
    ------
    ValueError
        If |r| < ARM_TOLERANCE_REL * min(a, b) (dead point of the lever).
    """
    r = moment_arm(theta1, act)
    if abs(r) < _arm_tolerance_m(act):
        raise ValueError("moment arm vanishes: the cylinder cannot produce hip torque here")
    return -tau_nm / r


@kernel
def force_rate_from_torque(tau_nm: float, dtau_nmps: float, theta1: float, dtheta1: float,
                           act) -> float:
    """Time derivative of F = -tau / r (N/s), the F_d' input of the force controller.

    F' = -tau'/r + tau r' theta1' / r^2 with r' = dr/dtheta1.

    Parameters
    ----------
    tau_nm, dtau_nmps : float
        Desired hip torque (N m) and its rate (N m/s).
    theta1, dtheta1 : float
        Upper-leg angle (rad) and rate (rad/s).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        dF/dt (N/s).

    Raises
    ------
    ValueError
        If the moment arm vanishes (as :func:`force_from_torque`).
    """
    r = moment_arm(theta1, act)
    if abs(r) < _arm_tolerance_m(act):
        raise ValueError("moment arm vanishes: the cylinder cannot produce hip torque here")
    return -dtau_nmps / r + tau_nm * moment_arm_derivative(theta1, act) * dtheta1 / (r * r)


@kernel
def piston_velocity(theta1: float, dtheta1: float, act) -> float:
    """Piston velocity x' = (dc/dtheta1) theta1' = -r theta1' (m/s).

    Parameters
    ----------
    theta1 : float
        Upper-leg angle (rad).
    dtheta1 : float
        Its rate (rad/s).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        x' (m/s).
    """
    return -moment_arm(theta1, act) * dtheta1


@kernel
def theta1_from_piston(x_m: float, act) -> float:
    """Upper-leg angle on the working branch from the piston position (inverse of x(theta1)).

    theta1 = gamma - sigma acos((a^2 + b^2 - c^2) / (2 a b)), c = x + c0,
    sigma = sign(sin gamma), wrapped to (-pi, pi].

    Parameters
    ----------
    x_m : float
        Piston position (m).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        theta1 (rad), the unique solution on the working branch.

    Raises
    ------
    ValueError
        If c = x + c0 is not strictly between |a - b| and a + b with a
        non-vanishing moment arm (no solution, or a dead point of the lever).
    """
    a = act.lever_length_m
    b = act.leg_attach_m
    c = x_m + act.cylinder_retracted_m
    if not (c > abs(a - b) and c < a + b):
        raise ValueError("piston position outside the lever geometry (|a - b| < c < a + b)")
    cos_phi = (a * a + b * b - c * c) / (2.0 * a * b)
    cos_phi = min(1.0, max(-1.0, cos_phi))
    phi = math.acos(cos_phi)
    if a * b * math.sin(phi) / c < _arm_tolerance_m(act):
        raise ValueError("piston position at a dead point of the lever (moment arm vanishes)")
    theta1 = act.lever_angle_rad - _branch_sign(act) * phi
    return math.atan2(math.sin(theta1), math.cos(theta1))


def check_working_range(act: ActuatorParams, theta1_min: float, theta1_max: float,
                        samples: int = 201) -> tuple[float, float, float]:
    """Check at start-up that theta1 in [theta1_min, theta1_max] is a usable range.

    Parameters
    ----------
    act : ActuatorParams
        Actuator parameters (the dataclass; a kernel tuple is accepted too).
    theta1_min, theta1_max : float
        The range of upper-leg angles the robot will use (rad).
    samples : int
        Grid points checked in addition to the analytic dead-point test.

    Returns
    -------
    (x_min_m, x_max_m, min_abs_arm_m) : tuple of float
        Piston travel used and the smallest |moment arm| over the range.

    Raises
    ------
    ConfigError
        If the range is empty or not finite, contains a dead point of the lever
        (moment arm vanishes), is not on the working branch (where
        :func:`theta1_from_piston` inverts), or needs the piston outside
        [0, stroke_m].
    """
    kp = kernel_params(act) if isinstance(act, ActuatorParams) else act
    lo, hi = float(theta1_min), float(theta1_max)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ConfigError(f"invalid theta1 range [{theta1_min!r}, {theta1_max!r}]")
    gamma = kp.lever_angle_rad
    # sin(gamma - theta1) = 0 at theta1 = gamma - n pi: any such n inside the range?
    n_lo = math.ceil((gamma - hi) / math.pi)
    n_hi = math.floor((gamma - lo) / math.pi)
    if n_lo <= n_hi:
        dead = gamma - n_lo * math.pi
        raise ConfigError(f"moment arm vanishes at theta1 = {dead:.4f} rad inside "
                          f"[{lo:.4f}, {hi:.4f}] rad")
    grid = np.linspace(lo, hi, max(int(samples), 2))
    arms = np.array([moment_arm(float(t), kp) for t in grid])
    xs = np.array([piston_position(float(t), kp) for t in grid])
    tol = ARM_TOLERANCE_REL * min(kp.lever_length_m, kp.leg_attach_m)
    sigma = 1.0 if math.sin(gamma) >= 0.0 else -1.0
    if np.min(np.abs(arms)) < tol:
        raise ConfigError(f"moment arm vanishes in [{lo:.4f}, {hi:.4f}] rad "
                          f"(min |r| = {np.min(np.abs(arms)):.3g} m)")
    if np.any(sigma * arms <= 0.0):
        raise ConfigError(f"theta1 range [{lo:.4f}, {hi:.4f}] rad is not on the working branch "
                          "of the lever (the one holding theta1 = 0)")
    stroke = kp.stroke_m
    if np.min(xs) < 0.0 or np.max(xs) > stroke:
        raise ConfigError(f"theta1 range [{lo:.4f}, {hi:.4f}] rad needs piston positions "
                          f"{np.min(xs):.4f}..{np.max(xs):.4f} m outside [0, {stroke:.4f}] m")
    return float(np.min(xs)), float(np.max(xs)), float(np.min(np.abs(arms)))
