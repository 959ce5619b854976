"""Which plant states are physical: the check after every period of a simulation.

Outside these bounds the integration has diverged (a step too long for the
spool's bandwidth, a chamber emptied), and nothing after it means anything:
the offline simulator stops the run, the sim node ends with the reason
(:class:`hipwalk_sim.core.simulated_leg.PlantFailure`).
"""
from __future__ import annotations

import math

from hipwalk_control.core.geometry import piston_position
from hipwalk_control.core.kernel import kernel
from hipwalk_sim.core.plant import DSPOOL, DTHETA1, P1, P2, THETA1, THETA2

#: Minimum chamber pressure of a physical state, as a fraction of ambient.
MIN_PRESSURE_FRACTION = 0.1
#: What :func:`plant_range_violation` returns: 0 in range, else the first check failed.
RANGE_OK, RANGE_PISTON, RANGE_P1, RANGE_P2, RANGE_DTHETA1, RANGE_THETA2, RANGE_DSPOOL = range(7)


@kernel
def plant_range_violation(state, act) -> int:
    """Which physical check the plant state fails first (:data:`RANGE_OK` if none).

    Checks, in order: piston within its stroke, both chamber pressures above
    :data:`MIN_PRESSURE_FRACTION` of ambient, theta1', theta2 and the spool
    rate finite. Outside this the integration has diverged (for example a
    step too long for the spool's bandwidth), and nothing after it means
    anything.

    Parameters
    ----------
    state : ndarray
        Plant state.
    act : ActuatorParamsK
        ``kernel_params`` of the plant's true ActuatorParams.

    Returns
    -------
    int
        One of the ``RANGE_*`` codes.
    """
    x = piston_position(state[THETA1], act)
    if not 0.0 <= x <= act.stroke_m:
        return RANGE_PISTON
    if not state[P1] > MIN_PRESSURE_FRACTION * act.ambient_pressure_pa:
        return RANGE_P1
    if not state[P2] > MIN_PRESSURE_FRACTION * act.ambient_pressure_pa:
        return RANGE_P2
    if not math.isfinite(state[DTHETA1]):
        return RANGE_DTHETA1
    if not math.isfinite(state[THETA2]):
        return RANGE_THETA2
    if not math.isfinite(state[DSPOOL]):
        return RANGE_DSPOOL
    return RANGE_OK


@kernel
def plant_in_range(state, act) -> bool:
    """True while the plant is physical (:func:`plant_range_violation` finds nothing)."""
    return plant_range_violation(state, act) == RANGE_OK
