"""A passive walking gait: the compass-gait limit cycle of Table 1's legs on a shallow slope.

The paper's future work is "inputting a passive gait trajectory into the
controller to produce an active walker". This module computes such a
trajectory (McGeer 1990; Goswami, Thuilot & Espiau 1996; Garcia et al. 1998):

Model
-----
Two identical rigid legs joined at a frictionless hip, walking down a slope
of angle gamma (``gaits.passive.slope_rad``) with no actuation. Each leg is
the rig's leg with its knee on the stop (the "locked-knee single link" of
:mod:`hipwalk_control.core.hybrid_smc`): mass m = m1 + m2, centre of mass at
r = (m1 lc1 + m2 (l1 + lc2))/m from the hip, inertia about the hip
I_h = M11(theta2 = stop) of the leg model, length l = l1 + l2; an optional
point mass M_H at the hip (``gaits.passive.hip_mass_kg``; Table 1 has
none). With Table 1: m = 0.89 kg, r = 0.275 m, I_h = 0.124 kg m^2,
l = 0.8275 m. (For a knee stop at an angle other than 0 the centre of mass
is taken on the hip-foot line, at its true distance: an approximation.)

Coordinates (world vertical, y up): ``qs`` is the stance leg's angle from
the upward vertical at the stance foot (positive: hip ahead, downhill);
``qw`` the swing leg's angle from the downward vertical at the hip
(positive forward). In the rig's convention (theta1 of a leg: angle from the
downward vertical at the hip, positive forward) the stance leg is at
-qs and the swing leg at qw. With d = l - r, I_c = I_h - m r^2,
h = m l r and sigma = qs + qw, Lagrange's equations of the swing phase are

    M11 qs'' + M12 qw'' = h sin(sigma) qw'^2 + (M_H l + m d + m l) g sin(qs)
    M12 qs'' + I_h qw'' = h sin(sigma) qs'^2 - m g r sin(qw)

with M11 = (M_H + m) l^2 + m d^2 + I_c and M12 = h cos(sigma)
(:func:`swing_rates`; the tests check them through the conservation of
:func:`mechanical_energy`). Foot scuffing at mid-stance is ignored, as in
every compass-gait study (the rig's knees give the clearance).

Heel strike happens when the swing foot reaches the slope, i.e. the legs
are symmetric about the slope normal: qw = qs - 2 gamma with the swing foot
coming down (qw - qs + 2 gamma decreasing through 0) and the stance leg past
the normal. The impact is instantaneous and plastic: the new stance foot
sticks, the old stance foot leaves the ground without an impulse. The
post-impact rates come from the floating-base model (hip position and both
leg angles, mass matrix D): D (q'+ - q'-) = J^T F, J q'+ = 0, with J the
Jacobian of the new stance foot (:func:`heel_strike`); then the legs swap
roles (qs+ = -qw-, qw+ = -qs-). Kinetic energy is lost; on the limit cycle
the loss equals the work of gravity over one step, (M_H + 2 m) g L sin(gamma)
with L = 2 l sin(qs- - gamma) the step length (tested).

Step-to-step map and limit cycle
--------------------------------
The Poincare section is the state just after heel strike, z = (qs, qs', qw')
(qw = qs - 2 gamma there). :func:`step_map` integrates one step
(scipy.integrate.solve_ivp with an event at heel strike) and applies the
impact. The period-one gait is a fixed point z* = P(z*), found with
scipy.optimize.root from the best point of a coarse scan; its stability is
given by the eigenvalues of the Jacobian dP/dz at z* (central differences):
all inside the unit circle means the passive walker returns to the gait
after a small disturbance. Measured (Table 1, gamma = 0.02 rad, no hip
mass): z* = (-0.1719 rad, 0.9895 rad/s, -0.7599 rad/s), step time 0.724 s,
eigenvalues 0.006 +- 0.453j and 0.272 (moduli 0.45, 0.45, 0.27): stable.

The reference
-------------
One leg's hip angle over a stride (two steps: swing, then stance, as
theta1 = qw then -qs) is continuous, with small jumps of its rate at the
two heel strikes. It is fitted by a Fourier series of
``gaits.passive.harmonics`` harmonics (least squares, with Lanczos sigma
factors so the rate jumps do not ring in theta1d''), which makes it smooth
and periodic with omega = 2 pi / stride time. The time origin is moved to a
zero crossing of theta1 with the leg moving back (mid-stance), like the
sine gaits, so the rig starts at rest at theta1 = 0 on the path. The result
is a :class:`~hipwalk_control.core.params.Gait` named ``passive`` whose
``amplitude_rad`` is half the series' peak-to-peak range, ``omega_radps``
the stride frequency and ``fourier`` the normalised coefficients
(a0, a1, b1, a2, b2, ...): theta1d(t) = amplitude (a0 + sum_k a_k cos(k w t)
+ b_k sin(k w t)) (:func:`hipwalk_control.core.gaits.shaped_reference`). The
other leg of the walker is the same curve half a stride later
(:func:`hipwalk_control.core.gaits.gait_kernel_args` with ``mirrored=True``).

Fit (10 harmonics): 4 mrad RMS from the integrated stride; amplitude
0.238 rad, omega 4.34 rad/s (stride 1.448 s). Heel-strike loss 0.1102 J per
step, equal to the slope's gravity work.

Cost: about 1.5 s per parameter set (plus importing scipy, about 1 s);
:func:`passive_gait` keeps the result per process and in a small JSON file
(under ``$HIPWALK_CACHE_DIR``, default ``hipwalk_cache`` beside numba's cache
in ``build/``, else ``~/.cache/hipwalk``), keyed by the parameters and this
file's source, so a node starts with it at once. ``python -m
hipwalk_control.core.passive_gait [--slope S]`` prints the figures.
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hipwalk_control.core.params import ConfigError, Gait, PassiveGaitParams, RobotParams

#: Relative and absolute tolerances of the step integration (the fixed point
#: is solved to about 1e-10 with them; the map's Jacobian uses steps of 1e-6).
_RTOL = 1e-10
_ATOL = 1e-12
_JACOBIAN_STEP = 1e-6
#: Heel strike is not detected before the stance leg is this far past the
#: slope normal (rad): the mid-stance crossing of the same surface is foot scuff.
_SCUFF_MARGIN_RAD = 0.02
#: Samples per stride for the Fourier fit.
_FIT_SAMPLES = 2048


@dataclass(frozen=True)
class CompassModel:
    """Compass-gait walker built from the rig's leg (SI units)."""

    leg_mass_kg: float
    leg_length_m: float
    com_from_hip_m: float
    inertia_hip_kgm2: float
    hip_mass_kg: float
    gravity_mps2: float
    slope_rad: float


def compass_model(robot: RobotParams, passive: PassiveGaitParams) -> CompassModel:
    """The compass-gait walker of two rig legs with the knee on its stop.

    Parameters
    ----------
    robot : RobotParams
        Table 1 (lengths m, masses kg, inertias kg m^2) and the knee-stop angle.
    passive : PassiveGaitParams
        Slope (rad) and hip mass (kg).

    Returns
    -------
    CompassModel
    """
    if not isinstance(robot, RobotParams) or not isinstance(passive, PassiveGaitParams):
        raise ValueError("compass_model needs RobotParams and PassiveGaitParams")
    stop = robot.knee_stop_angle_rad
    m1, m2 = robot.upper_mass_kg, robot.lower_mass_kg
    l1, lc1, lc2 = robot.upper_length_m, robot.upper_com_m, robot.lower_com_m
    # The lower leg's centre of mass with the knee at the stop angle, in the
    # upper leg's frame (along the leg, and across it for a bent stop).
    x2 = lc2 * math.sin(stop)
    y2 = l1 + lc2 * math.cos(stop)
    mass = m1 + m2
    cx, cy = m2 * x2 / mass, (m1 * lc1 + m2 * y2) / mass
    inertia = (robot.upper_inertia_kgm2 + m1 * lc1 * lc1 + robot.lower_inertia_kgm2
               + m2 * (x2 * x2 + y2 * y2))
    length = math.hypot(robot.lower_length_m * math.sin(stop),
                        l1 + robot.lower_length_m * math.cos(stop))
    return CompassModel(leg_mass_kg=mass, leg_length_m=length, com_from_hip_m=math.hypot(cx, cy),
                        inertia_hip_kgm2=inertia, hip_mass_kg=passive.hip_mass_kg,
                        gravity_mps2=robot.gravity_mps2, slope_rad=passive.slope_rad)


def swing_rates(x: np.ndarray, model: CompassModel) -> np.ndarray:
    """Time derivative of the swing-phase state x = (qs, qw, qs', qw') (rad, rad/s).

    Returns
    -------
    ndarray, shape (4,)
        (qs', qw', qs'', qw'') in rad/s and rad/s^2.
    """
    qs, qw, ws, ww = x
    m, l, r = model.leg_mass_kg, model.leg_length_m, model.com_from_hip_m
    g, mh, ih = model.gravity_mps2, model.hip_mass_kg, model.inertia_hip_kgm2
    d = l - r
    ic = ih - m * r * r
    h = m * l * r
    sigma = qs + qw
    c, s = math.cos(sigma), math.sin(sigma)
    m11 = (mh + m) * l * l + m * d * d + ic
    m12 = h * c
    f1 = h * s * ww * ww + (mh * l + m * d + m * l) * g * math.sin(qs)
    f2 = h * s * ws * ws - m * g * r * math.sin(qw)
    det = m11 * ih - m12 * m12
    return np.array([ws, ww, (ih * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det])


def mechanical_energy(x: np.ndarray, model: CompassModel) -> tuple[float, float]:
    """Kinetic and potential energy (J) of the walker, potential from the stance foot's height."""
    qs, qw, ws, ww = x
    m, l, r = model.leg_mass_kg, model.leg_length_m, model.com_from_hip_m
    g, mh, ih = model.gravity_mps2, model.hip_mass_kg, model.inertia_hip_kgm2
    d = l - r
    ic = ih - m * r * r
    kinetic = 0.5 * (((mh + m) * l * l + m * d * d + ic) * ws * ws
                     + 2.0 * m * l * r * math.cos(qs + qw) * ws * ww + ih * ww * ww)
    potential = g * ((mh * l + m * d + m * l) * math.cos(qs) - m * r * math.cos(qw))
    return kinetic, potential


def heel_strike(x_minus: np.ndarray, model: CompassModel) -> tuple[np.ndarray, float]:
    """Plastic impact of the swing foot, then the legs swap roles.

    Parameters
    ----------
    x_minus : ndarray, shape (4,)
        State (qs, qw, qs', qw') just before the impact (rad, rad/s).
    model : CompassModel

    Returns
    -------
    (x_plus, kinetic_loss_j)
        The state just after, with the new stance leg first, and the kinetic
        energy lost (J, >= 0).
    """
    qs, qw, ws, ww = x_minus
    m, l, r = model.leg_mass_kg, model.leg_length_m, model.com_from_hip_m
    ic = model.inertia_hip_kgm2 - m * r * r
    # Floating base q = (x_hip, y_hip, qs, qw); stance leg centre of mass at
    # hip - r (sin qs, cos qs), swing leg centre of mass at hip + r (sin qw, -cos qw).
    j_stance = np.array([[1.0, 0.0, -r * math.cos(qs), 0.0], [0.0, 1.0, r * math.sin(qs), 0.0]])
    j_swing = np.array([[1.0, 0.0, 0.0, r * math.cos(qw)], [0.0, 1.0, 0.0, r * math.sin(qw)]])
    mass_matrix = model.hip_mass_kg * np.diag([1.0, 1.0, 0.0, 0.0])
    mass_matrix += m * (j_stance.T @ j_stance + j_swing.T @ j_swing)
    mass_matrix[2, 2] += ic
    mass_matrix[3, 3] += ic
    rates = np.array([l * ws * math.cos(qs), -l * ws * math.sin(qs), ws, ww])
    # The new stance foot, hip + l (sin qw, -cos qw), sticks.
    j_foot = np.array([[1.0, 0.0, 0.0, l * math.cos(qw)], [0.0, 1.0, 0.0, l * math.sin(qw)]])
    system = np.block([[mass_matrix, -j_foot.T], [j_foot, np.zeros((2, 2))]])
    solution = np.linalg.solve(system, np.concatenate([mass_matrix @ rates, np.zeros(2)]))
    after = solution[:4]
    loss = 0.5 * (rates @ mass_matrix @ rates - after @ mass_matrix @ after)
    return np.array([-qw, -qs, -after[3], -after[2]]), float(loss)


def _heel_strike_event(model: CompassModel):
    gamma = model.slope_rad

    def event(t, x):  # noqa: ARG001
        if x[0] - gamma < _SCUFF_MARGIN_RAD:
            return 1.0  # mid-stance scuff: not a heel strike
        return x[1] - x[0] + 2.0 * gamma

    event.terminal = True
    event.direction = -1.0
    return event


def _section_state(z: np.ndarray, model: CompassModel) -> np.ndarray:
    return np.array([z[0], z[0] - 2.0 * model.slope_rad, z[1], z[2]])


def integrate_step(z: np.ndarray, model: CompassModel, rtol: float = _RTOL,
                   dense: bool = False, max_time_s: float = 10.0):
    """One swing phase from the section state z up to heel strike.

    Returns
    -------
    scipy OdeResult or None
        ``None`` if no heel strike happens within ``max_time_s`` (the walker
        falls or stops).
    """
    from scipy.integrate import solve_ivp

    z = np.asarray(z, dtype=float)
    result = solve_ivp(lambda t, x: swing_rates(x, model), (0.0, max_time_s),
                       _section_state(z, model), events=_heel_strike_event(model), rtol=rtol,
                       atol=_ATOL, dense_output=dense)
    if result.status != 1 or not result.t_events[0].size:
        return None
    return result


def step_map(z: np.ndarray, model: CompassModel, rtol: float = _RTOL) -> np.ndarray | None:
    """Poincare map: the post-impact section state z = (qs, qs', qw') one step later.

    Returns ``None`` if the walker does not reach the next heel strike.
    """
    result = integrate_step(z, model, rtol)
    if result is None:
        return None
    x_plus, _ = heel_strike(result.y_events[0][0], model)
    return np.array([x_plus[0], x_plus[2], x_plus[3]])


@dataclass(frozen=True)
class LimitCycle:
    """A period-one passive gait (SI units).

    Attributes
    ----------
    fixed_point : ndarray, shape (3,)
        z* = (qs, qs', qw') just after heel strike (rad, rad/s, rad/s).
    residual : float
        |P(z*) - z*| (max norm).
    jacobian : ndarray, shape (3, 3)
        dP/dz at z*.
    eigenvalues : ndarray, shape (3,)
        Of the Jacobian (complex); stable if all moduli are < 1.
    step_time_s : float
    pre_impact : ndarray, shape (4,)
        (qs, qw, qs', qw') just before heel strike.
    kinetic_loss_j : float
        Energy lost at heel strike (J).
    step_length_m : float
        Distance between the feet at heel strike (m).
    model : CompassModel
    """

    fixed_point: np.ndarray
    residual: float
    jacobian: np.ndarray
    eigenvalues: np.ndarray
    step_time_s: float
    pre_impact: np.ndarray
    kinetic_loss_j: float
    step_length_m: float
    model: CompassModel

    @property
    def stable(self) -> bool:
        """All eigenvalues of the step-to-step map inside the unit circle."""
        return bool(np.all(np.abs(self.eigenvalues) < 1.0))


def _initial_guess(model: CompassModel) -> np.ndarray:
    # Coarse scan over the post-impact stance angle and rate (swing rate 0),
    # loose tolerance; the root finder polishes the best point.
    gamma = model.slope_rad
    scale = math.sqrt(model.gravity_mps2 / model.leg_length_m)
    best, best_z = math.inf, None
    for half_angle in (0.08, 0.14, 0.2, 0.26, 0.32):
        for rate in (0.5, 1.0, 1.5, 2.0, 2.5):
            z = np.array([gamma - half_angle, rate * scale * half_angle, 0.0])
            z_next = step_map(z, model, rtol=1e-6)
            if z_next is None:
                continue
            distance = float(np.max(np.abs(z_next - z)))
            if distance < best:
                best, best_z = distance, z
    if best_z is None:
        raise ConfigError(f"passive gait: no step completes on slope {gamma} rad "
                          "(the walker falls back or stops)")
    return best_z


def find_limit_cycle(model: CompassModel) -> LimitCycle:
    """Fixed point of :func:`step_map`, its Jacobian and eigenvalues.

    Raises
    ------
    ConfigError
        No period-one gait found for these parameters (one-line reason).
    """
    from scipy.optimize import root

    def residual(z):
        z_next = step_map(z, model)
        # Steer the root finder away from states that never reach a heel strike.
        return z_next - z if z_next is not None else np.full(3, 10.0)

    guess = _initial_guess(model)
    solution = root(residual, guess, method="hybr", options={"xtol": 1e-12})
    z = solution.x
    error = float(np.max(np.abs(residual(z))))
    if error > 1e-8 or not z[0] < model.slope_rad - _SCUFF_MARGIN_RAD:
        raise ConfigError(f"passive gait: no limit cycle found on slope {model.slope_rad} rad "
                          f"(residual {error:.2g})")
    jacobian = np.empty((3, 3))
    for i in range(3):
        dz = np.zeros(3)
        dz[i] = _JACOBIAN_STEP
        plus, minus = step_map(z + dz, model), step_map(z - dz, model)
        if plus is None or minus is None:
            raise ConfigError("passive gait: the step map is not defined around its fixed point")
        jacobian[:, i] = (plus - minus) / (2.0 * _JACOBIAN_STEP)
    step = integrate_step(z, model)
    x_minus = step.y_events[0][0]
    _, loss = heel_strike(x_minus, model)
    length = 2.0 * model.leg_length_m * math.sin(x_minus[0] - model.slope_rad)
    return LimitCycle(fixed_point=z, residual=error, jacobian=jacobian,
                      eigenvalues=np.linalg.eigvals(jacobian), step_time_s=float(step.t_events[0][0]),
                      pre_impact=np.array(x_minus), kinetic_loss_j=loss, step_length_m=length,
                      model=model)


def stride_hip_angle(cycle: LimitCycle, n_samples: int = _FIT_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """One leg's hip angle over a stride: swing (theta1 = qw), then stance (theta1 = -qs).

    Returns
    -------
    (t_s, theta1_rad) : ndarrays of shape (n_samples,)
        Uniform samples over [0, 2 T_step), from the heel strike that starts the swing.
    """
    step = integrate_step(cycle.fixed_point, cycle.model, dense=True)
    t_step = float(step.t_events[0][0])
    t = np.arange(n_samples) * (2.0 * t_step / n_samples)
    swing = t < t_step
    theta = np.empty(n_samples)
    # The same step serves both legs: in the second step this leg is the stance leg.
    theta[swing] = step.sol(t[swing])[1]
    theta[~swing] = -step.sol(t[~swing] - t_step)[0]
    return t, theta


def fourier_fit(phase: np.ndarray, values: np.ndarray, harmonics: int) -> np.ndarray:
    """Least-squares Fourier coefficients (a0, a1, b1, ..., aK, bK), Lanczos-smoothed.

    Parameters
    ----------
    phase : ndarray
        Phase of each sample (rad, one period = 2 pi).
    values : ndarray
        Samples.
    harmonics : int
        K >= 1.
    """
    columns = [np.ones_like(phase)]
    for k in range(1, harmonics + 1):
        columns += [np.cos(k * phase), np.sin(k * phase)]
    coefficients = np.linalg.lstsq(np.column_stack(columns), values, rcond=None)[0]
    # Lanczos sigma factors damp the Gibbs ringing of the truncated series
    # around the two rate jumps (heel strikes), which theta1d'' would amplify.
    for k in range(1, harmonics + 1):
        sigma = np.sinc(k / (harmonics + 1.0))
        coefficients[2 * k - 1:2 * k + 1] *= sigma
    return coefficients


def fourier_values(coefficients: np.ndarray, phase: np.ndarray, derivative: int = 0) -> np.ndarray:
    """The series (or its ``derivative``-th derivative with respect to the phase) at ``phase``."""
    phase = np.asarray(phase, dtype=float)
    out = np.full_like(phase, coefficients[0] if derivative == 0 else 0.0)
    for k in range(1, (len(coefficients) - 1) // 2 + 1):
        a, b = coefficients[2 * k - 1], coefficients[2 * k]
        # d^n/dphi^n of a cos(k phi) + b sin(k phi): rotate by n quarter turns, scale by k^n.
        c, s = np.cos(k * phase + derivative * math.pi / 2), np.sin(k * phase + derivative * math.pi / 2)
        out = out + k ** derivative * (a * c + b * s)
    return out


def shift_phase(coefficients: np.ndarray, phase0: float) -> np.ndarray:
    """Coefficients of f(phase + phase0) given those of f."""
    out = np.array(coefficients, dtype=float)
    for k in range(1, (len(out) - 1) // 2 + 1):
        a, b = coefficients[2 * k - 1], coefficients[2 * k]
        c, s = math.cos(k * phase0), math.sin(k * phase0)
        out[2 * k - 1] = a * c + b * s
        out[2 * k] = b * c - a * s
    return out


@dataclass(frozen=True)
class PassiveReference:
    """The fitted periodic reference of one leg and its limit cycle's figures."""

    gait: Gait
    fit_rms_rad: float
    stride_time_s: float
    fixed_point: tuple
    eigenvalues: tuple          # (real, imag) pairs
    step_time_s: float
    kinetic_loss_j: float
    gravity_work_j: float
    step_length_m: float


def compute_passive_reference(robot: RobotParams, passive: PassiveGaitParams) -> PassiveReference:
    """Limit cycle, fit and normalisation, without any cache (see :func:`passive_reference`)."""
    model = compass_model(robot, passive)
    cycle = find_limit_cycle(model)
    t, theta = stride_hip_angle(cycle)
    stride_s = 2.0 * cycle.step_time_s
    omega = 2.0 * math.pi / stride_s
    coefficients = fourier_fit(omega * t, theta, passive.harmonics)
    fit_rms = float(np.sqrt(np.mean((fourier_values(coefficients, omega * t) - theta) ** 2)))
    # Time origin: the zero crossing with the leg moving back (mid-stance).
    dense = np.linspace(0.0, 2.0 * math.pi, 4096, endpoint=False)
    values = fourier_values(coefficients, dense)
    down = np.flatnonzero((values[:-1] > 0.0) & (values[1:] <= 0.0))
    if down.size != 1:
        raise ConfigError(f"passive gait: the fitted hip angle crosses zero backwards "
                          f"{down.size} times per stride (expected once)")
    from scipy.optimize import brentq

    i = int(down[0])
    phase0 = brentq(lambda p: float(fourier_values(coefficients, np.array([p]))[0]),
                    dense[i], dense[i + 1], xtol=1e-15)
    coefficients = shift_phase(coefficients, phase0)
    values = fourier_values(coefficients, dense)
    amplitude = 0.5 * float(values.max() - values.min())
    gait = Gait("passive", amplitude, omega, fourier=tuple(float(c) for c in coefficients / amplitude))
    m = model
    gravity_work = (m.hip_mass_kg + 2.0 * m.leg_mass_kg) * m.gravity_mps2 * cycle.step_length_m \
        * math.sin(m.slope_rad)
    return PassiveReference(
        gait=gait, fit_rms_rad=fit_rms, stride_time_s=stride_s,
        fixed_point=tuple(float(v) for v in cycle.fixed_point),
        eigenvalues=tuple((float(e.real), float(e.imag)) for e in cycle.eigenvalues),
        step_time_s=cycle.step_time_s, kinetic_loss_j=cycle.kinetic_loss_j,
        gravity_work_j=gravity_work, step_length_m=cycle.step_length_m)


def _cache_file(robot: RobotParams, passive: PassiveGaitParams) -> Path:
    base = os.environ.get("HIPWALK_CACHE_DIR")
    if not base:
        numba_dir = os.environ.get("NUMBA_CACHE_DIR")
        base = (os.path.join(os.path.dirname(numba_dir.rstrip("/")), "hipwalk_cache") if numba_dir
                else os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")),
                                  "hipwalk"))
    key = hashlib.sha256(json.dumps([asdict(robot), asdict(passive)], sort_keys=True).encode()
                         + Path(__file__).read_bytes()).hexdigest()[:16]
    return Path(base) / f"passive_gait_{key}.json"


@functools.lru_cache(maxsize=8)
def passive_reference(robot: RobotParams, passive: PassiveGaitParams) -> PassiveReference:
    """:func:`compute_passive_reference`, kept per process and in a JSON file (see module doc)."""
    path = _cache_file(robot, passive)
    try:
        data = json.loads(path.read_text())
        data["gait"] = Gait("passive", data["gait"]["amplitude_rad"], data["gait"]["omega_radps"],
                            fourier=tuple(data["gait"]["fourier"]))
        data["fixed_point"] = tuple(data["fixed_point"])
        data["eigenvalues"] = tuple(tuple(e) for e in data["eigenvalues"])
        return PassiveReference(**data)
    except (OSError, ValueError, KeyError, TypeError):
        pass
    reference = compute_passive_reference(robot, passive)
    record = asdict(reference)
    record["gait"] = {"amplitude_rad": reference.gait.amplitude_rad,
                      "omega_radps": reference.gait.omega_radps,
                      "fourier": list(reference.gait.fourier)}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(record, indent=1))
        os.replace(tmp, path)  # atomic: concurrent nodes never read half a file
    except OSError:
        pass  # no writable cache: compute again next time
    return reference


def passive_gait(robot: RobotParams, passive: PassiveGaitParams) -> Gait:
    """The ``passive`` gait (amplitude rad, omega rad/s, normalised Fourier shape)."""
    return passive_reference(robot, passive).gait
