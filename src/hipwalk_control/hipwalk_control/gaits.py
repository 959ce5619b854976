"""Desired hip trajectories (paper eqs 39-41): theta1d(t) = -amplitude sin(omega t).

The paper's stroll, average and brisk walks share the amplitude 0.3 rad and
differ in omega (pi/2, pi, 2 pi rad/s); the values live in gaits.yaml. The
other leg tracks -theta1d: pass a negated amplitude (``mirrored=True`` in
:func:`reference_for_gait`).
"""
from __future__ import annotations

import math

import numpy as np

from hipwalk_control.kernel import kernel
from hipwalk_control.params import Gait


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


def reference_for_gait(t_s: float | np.ndarray, gait: Gait, mirrored: bool = False):
    """:func:`gait_reference` for a :class:`~hipwalk_control.params.Gait`.

    Parameters
    ----------
    t_s : float or array_like
        Time(s) since the gait started (s).
    gait : Gait
        Amplitude (rad) and omega (rad/s).
    mirrored : bool
        True for the other leg, which tracks -theta1d.

    Returns
    -------
    (theta1d, dtheta1d, ddtheta1d)
        rad, rad/s, rad/s^2; floats for a scalar time, arrays of the shape of
        ``t_s`` otherwise.
    """
    if not isinstance(gait, Gait):
        raise ValueError(f"expected a params.Gait, got {type(gait).__name__}")
    amplitude = -gait.amplitude_rad if mirrored else gait.amplitude_rad
    times = np.asarray(t_s, dtype=float)
    if times.ndim == 0:
        return gait_reference(float(times), amplitude, gait.omega_radps)
    out = np.empty((3,) + times.shape)
    for index, t in np.ndenumerate(times):
        out[(slice(None),) + index] = gait_reference(float(t), amplitude, gait.omega_radps)
    return out[0], out[1], out[2]
