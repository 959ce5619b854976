"""The rig's sensors, sampled from the plant state (:mod:`hipwalk_sim.core.plant`).

:func:`sample_sensors`: the piston position (0 .. ``position_range_m``),
the knee angle (+-``knee_range_rad``/2) and both pressures
(``pressure_min_pa`` .. ``pressure_max_pa``), each plus Gaussian noise
(1-sigma ``*_noise_*``, from a caller-supplied standard-normal draw so that
runs are reproducible with a seeded numpy Generator) and then quantised to
``adc_bits`` bits (2^bits - 1 steps over the range, clipped at its ends).
"""
from __future__ import annotations

import math

from hipwalk_control.core.geometry import piston_position
from hipwalk_control.core.kernel import kernel
from hipwalk_sim.core.plant import P1, P2, THETA1, THETA2


@kernel
def quantise(value: float, lo: float, hi: float, bits: float) -> float:
    """ADC model: clip to [lo, hi] and round to one of 2^bits levels (2^bits - 1 steps).

    Parameters
    ----------
    value : float
        Analogue value (any unit).
    lo, hi : float
        Range mapped onto counts 0 .. 2^bits - 1.
    bits : float
        Resolution (bits).

    Returns
    -------
    float
        The value of the nearest count (same unit).
    """
    top = 2.0 ** bits - 1.0
    count = math.floor((value - lo) / (hi - lo) * top + 0.5)
    if count < 0.0:
        count = 0.0
    elif count > top:
        count = top
    return lo + count * (hi - lo) / top


@kernel
def sample_sensors(state, noise0: float, noise1: float, noise2: float, noise3: float,
                   sensors, act, ideal: bool) -> tuple:
    """Sample the rig's sensors from the plant state.

    Parameters
    ----------
    state : ndarray of float64
        Plant state.
    noise0, noise1, noise2, noise3 : float
        Standard-normal draws for the piston, knee, P1 and P2 sensors.
    sensors : SensorParamsK
        ``kernel_params(SensorParams)``.
    act : ActuatorParamsK
        Geometry (piston position from theta1).
    ideal : bool
        True: exact values, no noise, no quantisation.

    Returns
    -------
    (piston_m, theta2_rad, p1_pa, p2_pa) : tuple of float
    """
    x = piston_position(state[THETA1], act)
    th2 = state[THETA2]
    p1 = state[P1]
    p2 = state[P2]
    if ideal:
        return x, th2, p1, p2
    bits = sensors.adc_bits
    half = 0.5 * sensors.knee_range_rad
    xm = quantise(x + sensors.position_noise_m * noise0, 0.0, sensors.position_range_m, bits)
    th2m = quantise(th2 + sensors.knee_noise_rad * noise1, -half, half, bits)
    p1m = quantise(p1 + sensors.pressure_noise_pa * noise2, sensors.pressure_min_pa,
                   sensors.pressure_max_pa, bits)
    p2m = quantise(p2 + sensors.pressure_noise_pa * noise3, sensors.pressure_min_pa,
                   sensors.pressure_max_pa, bits)
    return xm, th2m, p1m, p2m
