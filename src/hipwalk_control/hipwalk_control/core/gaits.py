"""Desired hip trajectories (paper eqs 39-41): theta1d(t) = -amplitude sin(omega t).

The paper's stroll, average and brisk walks share the amplitude 0.3 rad and
differ in omega (pi/2, pi, 2 pi rad/s); the values live in gaits.yaml. The
other leg tracks -theta1d: pass a negated amplitude (``mirrored=True`` in
:func:`reference_for_gait`).

Periodic shapes (the ``passive`` gait of :mod:`hipwalk_control.core.passive_gait`)
are a Fourier series in the phase w t, passed to the kernels as a small
float64 array ``shape`` = (a0, a1, b1, a2, b2, ...):
theta1d = amplitude (a0 + sum_k a_k cos(k w t) + b_k sin(k w t))
(:func:`shaped_reference`). An empty array means the sine, computed by
:func:`gait_reference` itself, so the sine gaits stay bit-identical. The
other leg of a shaped gait tracks the same curve half a period later (the
other leg of a walker), which for the sine is -theta1d again.
:func:`gait_kernel_args` turns a :class:`~hipwalk_control.core.params.Gait` into
the kernels' (amplitude, omega, shape).
"""
from __future__ import annotations

import math

import numpy as np

from hipwalk_control.core.kernel import kernel
from hipwalk_control.core.params import Gait


@kernel
def gait_reference(t_s: float, amplitude_rad: float, omega_radps: float) -> tuple:
    """Desired hip angle and its first two time derivatives.

    Parameters
    ----------
    t_s : float
        Time since the gait started (s).
    amplitude_rad : float
        Amplitude (rad); a negative value gives the mirrored leg.
    omega_radps : float
        Angular frequency (rad/s).

    Returns
    -------
    (theta1d, dtheta1d, ddtheta1d) : tuple of float
        rad, rad/s, rad/s^2.
    """
    phase = omega_radps * t_s
    sin_phase = math.sin(phase)
    return (-amplitude_rad * sin_phase,
            -amplitude_rad * omega_radps * math.cos(phase),
            amplitude_rad * omega_radps * omega_radps * sin_phase)


@kernel
def shaped_reference(t_s: float, amplitude_rad: float, omega_radps: float, shape) -> tuple:
    """Desired hip angle and its first two derivatives for a sine or a Fourier shape.

    Parameters
    ----------
    t_s : float
        Time since the gait started (s).
    amplitude_rad : float
        Amplitude (rad); for the sine a negative value gives the mirrored leg.
    omega_radps : float
        Angular frequency of the phase (rad/s).
    shape : ndarray of float64
        Empty: the sine of :func:`gait_reference`. Otherwise (a0, a1, b1, ...,
        aK, bK), odd length: theta1d = amplitude (a0 + sum_k a_k cos(k phase)
        + b_k sin(k phase)), phase = omega t.

    Returns
    -------
    (theta1d, dtheta1d, ddtheta1d) : tuple of float
        rad, rad/s, rad/s^2.
    """
    n = shape.shape[0]
    if n == 0:
        return gait_reference(t_s, amplitude_rad, omega_radps)
    phase = omega_radps * t_s
    value = shape[0]
    rate = 0.0
    curvature = 0.0
    for k in range(1, (n - 1) // 2 + 1):
        a = shape[2 * k - 1]
        b = shape[2 * k]
        c = math.cos(k * phase)
        s = math.sin(k * phase)
        value += a * c + b * s
        rate += k * (b * c - a * s)
        curvature -= k * k * (a * c + b * s)
    return (amplitude_rad * value, amplitude_rad * omega_radps * rate,
            amplitude_rad * omega_radps * omega_radps * curvature)


#: The ``shape`` argument of the sine gaits.
SINE_SHAPE = np.zeros(0)


def gait_kernel_args(gait: Gait, mirrored: bool = False) -> tuple[float, float, np.ndarray]:
    """(amplitude_rad, omega_radps, shape) of ``gait`` for :func:`shaped_reference`.

    Parameters
    ----------
    gait : Gait
    mirrored : bool
        The other leg: -theta1d for the sine (negated amplitude), the same
        curve half a period later for a Fourier shape (coefficient k times (-1)^k).
    """
    if not isinstance(gait, Gait):
        raise ValueError(f"expected a params.Gait, got {type(gait).__name__}")
    if not gait.fourier:
        return (-gait.amplitude_rad if mirrored else gait.amplitude_rad), gait.omega_radps, SINE_SHAPE
    shape = np.array(gait.fourier, dtype=float)
    if mirrored:
        # f(phase + pi): cos(k (phase + pi)) = (-1)^k cos(k phase), same for sin.
        for k in range(1, (shape.size - 1) // 2 + 1):
            shape[2 * k - 1:2 * k + 1] *= (-1.0) ** k
    return gait.amplitude_rad, gait.omega_radps, shape


def gait_range(gait: Gait, mirrored: bool = False) -> tuple[float, float]:
    """Smallest and largest theta1d of ``gait`` over a period (rad)."""
    amplitude, omega, shape = gait_kernel_args(gait, mirrored)
    if shape.size == 0:
        return -abs(amplitude), abs(amplitude)
    period = 2.0 * math.pi / omega
    values = [shaped_reference(t, amplitude, omega, shape)[0]
              for t in np.linspace(0.0, period, 2001)]
    return min(values), max(values)


def matching_phase(old: Gait, old_phase_rad: float, new: Gait, mirrored: bool = False) -> float:
    """The phase of ``new`` that continues ``old``'s theta1d at ``old_phase_rad`` (for a live switch).

    Two sine gaits of equal amplitude share the curve in phase: the phase is
    kept as it is. Otherwise the new gait's phase is the one, within half a
    period of the old phase, where its theta1d equals the old theta1d and
    moves the same way (nearest such phase; if the old angle is outside the
    new gait's range, its nearest extreme), so theta1d stays continuous.

    Parameters
    ----------
    old, new : Gait
    old_phase_rad : float
        omega_old * t at the switch (rad).
    mirrored : bool
        The leg tracks the mirrored gait (see :func:`gait_kernel_args`).

    Returns
    -------
    float
        The new phase omega_new * t (rad).
    """
    a0, w0, s0 = gait_kernel_args(old, mirrored)
    a1, w1, s1 = gait_kernel_args(new, mirrored)
    if s0.size == 0 and s1.size == 0 and a0 == a1:
        return float(old_phase_rad)
    theta, rate, _ = shaped_reference(old_phase_rad / w0, a0, w0, s0)
    n = 4096
    phases = old_phase_rad + np.linspace(-math.pi, math.pi, n, endpoint=False)
    values = np.empty(n)
    rates = np.empty(n)
    for i, phase in enumerate(phases):
        values[i], rates[i], _ = shaped_reference(phase / w1, a1, w1, s1)
    cost = np.abs(values - theta)
    if rate != 0.0:
        cost = cost + np.where(np.sign(rates) == np.sign(rate), 0.0, 10.0)
    # Among equally good phases the nearest one (a tie-break far below the grid's error).
    cost = cost + 1e-9 * np.abs(phases - old_phase_rad)
    best = int(np.argmin(cost))
    phase = float(phases[best])
    # Polish the crossing with a few Newton steps (d theta / d phase = rate / omega).
    for _ in range(4):
        value, slope, _ = shaped_reference(phase / w1, a1, w1, s1)
        if slope == 0.0 or abs(value - theta) > 0.1 * abs(a1) + 1e-12:
            break
        step = (value - theta) / (slope / w1)
        if abs(step) > 2.0 * math.pi / n:
            break  # not a crossing (the old angle is out of range): keep the grid's best
        phase -= step
    return phase


def reference_for_gait(t_s: float | np.ndarray, gait: Gait, mirrored: bool = False):
    """:func:`shaped_reference` for a :class:`~hipwalk_control.core.params.Gait`.

    Parameters
    ----------
    t_s : float or array_like
        Time(s) since the gait started (s).
    gait : Gait
        Amplitude (rad), omega (rad/s) and shape.
    mirrored : bool
        True for the other leg (see :func:`gait_kernel_args`).

    Returns
    -------
    (theta1d, dtheta1d, ddtheta1d)
        rad, rad/s, rad/s^2; floats for a scalar time, arrays of the shape of
        ``t_s`` otherwise.
    """
    amplitude, omega, shape = gait_kernel_args(gait, mirrored)
    times = np.asarray(t_s, dtype=float)
    if times.ndim == 0:
        return shaped_reference(float(times), amplitude, omega, shape)
    out = np.empty((3,) + times.shape)
    for index, t in np.ndenumerate(times):
        out[(slice(None),) + index] = shaped_reference(float(t), amplitude, omega, shape)
    return out[0], out[1], out[2]


#: The ``ramp`` argument of a gait at full amplitude: (scale, dscale/dt, d2scale/dt2).
NO_RAMP = np.array([1.0, 0.0, 0.0])


def amplitude_ramp(t_s: float, start_s: float, duration_s: float, from_scale: float,
                   to_scale: float) -> tuple[float, float, float]:
    """A gait's amplitude scale moving smoothly from ``from_scale`` to ``to_scale``.

    The quintic "smootherstep" 6u^5 - 15u^4 + 10u^3 of u = (t - start) / duration:
    the scale, its rate and its curvature are continuous, and rate and curvature
    are zero at both ends, so the scaled reference theta1d, its rate and its
    acceleration stay continuous when the ramp starts and ends.

    Parameters
    ----------
    t_s : float
        Gait time now, s.
    start_s : float
        Gait time the ramp starts, s.
    duration_s : float
        Length of the ramp, s (0: a step at ``start_s``).
    from_scale, to_scale : float
        The scale before and after the ramp (1: the gait's own amplitude).

    Returns
    -------
    (scale, dscale, ddscale) : tuple of float
        1, 1/s, 1/s^2 (the ``ramp`` of :func:`hipwalk_control.core.cascade.trajectory_step`).
    """
    if duration_s <= 0.0 or t_s >= start_s + duration_s:
        return (to_scale if t_s >= start_s else from_scale), 0.0, 0.0
    if t_s <= start_s:
        return from_scale, 0.0, 0.0
    u = (t_s - start_s) / duration_s
    span = to_scale - from_scale
    shape = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
    rate = 30.0 * u * u * (1.0 - u) * (1.0 - u)
    curvature = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return (from_scale + span * shape, span * rate / duration_s,
            span * curvature / (duration_s * duration_s))


@kernel
def ramped_reference(reference: tuple, ramp) -> tuple:
    """A reference (theta1d, its rate, its acceleration) scaled by a ramp (scale, rate, curvature).

    Parameters
    ----------
    reference : tuple of float
        theta1d (rad), dtheta1d (rad/s), ddtheta1d (rad/s^2).
    ramp : ndarray of float64, shape (3,)
        The scale r and its first two time derivatives (:func:`amplitude_ramp`);
        :data:`NO_RAMP` leaves the reference as it is, to the bit.

    Returns
    -------
    (theta1d, dtheta1d, ddtheta1d) : tuple of float
        r f, r' f + r f', r'' f + 2 r' f' + r f''.
    """
    value, rate, acceleration = reference
    r, dr, ddr = ramp[0], ramp[1], ramp[2]
    return (r * value, dr * value + r * rate, ddr * value + 2.0 * dr * rate + r * acceleration)
