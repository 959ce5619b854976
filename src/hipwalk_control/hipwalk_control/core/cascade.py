"""One control period of each controller of the cascade, as the nodes run it.

The trajectory node and the force node each call one kernel of this module
per sensor sample; the offline closed-loop simulator calls the very same two
kernels in the same order. That is what makes the graph in lockstep mode and
the offline simulator agree (tests/test_graph_lockstep.py checks it).

Each controller keeps its own estimator state (both estimate from the same
sensor sample with the same code, so both see the same theta1 and rates):

1. :func:`trajectory_step`: estimator -> gait reference -> trajectory SMC
   -> hip torque. The law is ``trajectory.controller``: the paper's
   (:func:`hipwalk_control.core.trajectory_smc.trajectory_smc_law`, default) or
   the knee-stop-aware hybrid (:func:`hipwalk_control.core.hybrid_smc.hybrid_smc`),
   whose mode memory is the tail of the trajectory controller's state
   (:func:`new_trajectory_state`).
2. :func:`force_step`: estimator -> eq 29 (torque -> force) -> Fd' -> force
   SMC -> spool command.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from hipwalk_control.core.estimator import ESTIMATOR_STATE_SIZE, estimator_update, force_rate_update
from hipwalk_control.core.force_smc import force_smc
from hipwalk_control.core.gaits import ramped_reference, shaped_reference
from hipwalk_control.core.geometry import force_from_torque
from hipwalk_control.core.hybrid_smc import (HYBRID_CONTROLLER, HYBRID_STATE_SIZE, hybrid_smc,
                                            knee_stop_evidence)
from hipwalk_control.core.kernel import kernel
from hipwalk_control.core.params import kernel_params
from hipwalk_control.core.trajectory_smc import trajectory_smc_law

#: Length of the trajectory controller's state: the estimator's, then the hybrid law's.
TRAJECTORY_STATE_SIZE: int = ESTIMATOR_STATE_SIZE + HYBRID_STATE_SIZE


def new_trajectory_state() -> np.ndarray:
    """A fresh trajectory-controller state (estimator + hybrid mode), zeros."""
    return np.zeros(TRAJECTORY_STATE_SIZE)


@kernel
def clip(value: float, limit: float) -> tuple:
    """``value`` clipped to ``[-limit, limit]`` and whether it was clipped."""
    if value > limit:
        return limit, True
    if value < -limit:
        return -limit, True
    return value, False


class SensorSample(NamedTuple):
    """One sensor sample, as both controllers take it."""

    piston_m: float    # piston position, m
    theta2_rad: float  # knee angle, rad
    p1_pa: float       # chamber pressures, Pa
    p2_pa: float


class GaitArgs(NamedTuple):
    """The gait as the kernels take it (:func:`hipwalk_control.core.gaits.gait_kernel_args`)."""

    amplitude_rad: float  # rad; negative: the mirrored leg (sine)
    omega_radps: float    # rad/s
    shape: Any            # float64 array; empty for the sine


class TrajectoryParams(NamedTuple):
    """The trajectory controller's parameters (``kernel_params`` tuples and its limit)."""

    gains: Any              # kernel_params(TrajectoryGains)
    robot: Any              # kernel_params(RobotParams), the controller's model
    est: Any                # kernel_params(EstimatorParams)
    act: Any                # kernel_params(ActuatorParams)
    torque_limit_nm: float  # the torque command is clipped to +-this; inf for none


class ForceParams(NamedTuple):
    """The force controller's parameters (``kernel_params`` tuples and its limit)."""

    gains: Any            # kernel_params(ForceGains)
    est: Any              # kernel_params(EstimatorParams)
    act: Any              # kernel_params(ActuatorParams)
    force_limit_n: float  # the desired force is clipped to +-this; inf for none


def gait_args(amplitude_rad: float, omega_radps: float, shape: np.ndarray) -> GaitArgs:
    """:class:`GaitArgs` of ``gait_kernel_args``' three values (floats, a float64 array)."""
    return GaitArgs(float(amplitude_rad), float(omega_radps),
                    np.ascontiguousarray(shape, dtype=np.float64))


def trajectory_params(config) -> TrajectoryParams:
    """:class:`TrajectoryParams` of a ``params.Config`` (its trajectory gains as they are)."""
    return TrajectoryParams(kernel_params(config.trajectory), kernel_params(config.robot),
                            kernel_params(config.estimator), kernel_params(config.actuator),
                            float(config.limits.hip_torque_nm))


def force_params(config) -> ForceParams:
    """:class:`ForceParams` of a ``params.Config``."""
    return ForceParams(kernel_params(config.force), kernel_params(config.estimator),
                       kernel_params(config.actuator), float(config.limits.force_n))


@kernel
def trajectory_step(state, t_s: float, sample: SensorSample, dt_s: float, gait: GaitArgs,
                    ramp, params: TrajectoryParams) -> tuple:
    """Trajectory controller for one sensor sample.

    Parameters
    ----------
    state : ndarray of float64, shape (TRAJECTORY_STATE_SIZE,)
        This controller's state (:func:`new_trajectory_state`), updated in
        place: the estimator's, then the hybrid law's (its knee-stop evidence
        is updated under the paper's law too).
    t_s : float
        Gait time of the sample (s).
    sample : SensorSample
        Piston position (m), knee angle (rad), chamber pressures (Pa).
    dt_s : float
        Time since the previous sample (s).
    gait : GaitArgs
        Amplitude (rad), omega (rad/s), shape: see
        :func:`hipwalk_control.core.gaits.shaped_reference` and ``gait_kernel_args``.
    ramp : ndarray of float64, shape (3,)
        The gait's amplitude scale and its two time derivatives now (1/s, 1/s^2;
        :func:`hipwalk_control.core.gaits.amplitude_ramp`); ``gaits.NO_RAMP`` for none.
    params : TrajectoryParams

    Returns
    -------
    (hip_torque_nm, s_radps, theta1d_rad, error_rad, switching_gain_nm, theta1_rad,
     dtheta1_radps, saturated) : tuple
    """
    gains, robot, est, act, torque_limit_nm = params
    theta1, dtheta1, theta2, dtheta2 = estimator_update(
        state, sample.piston_m, sample.theta2_rad, sample.p1_pa, sample.p2_pa, dt_s, est,
        act)[:4]
    theta1d, dtheta1d, ddtheta1d = ramped_reference(
        shaped_reference(t_s, gait.amplitude_rad, gait.omega_radps, gait.shape), ramp)
    if gains.controller_id == HYBRID_CONTROLLER:
        torque, s, error, switching_gain = hybrid_smc(
            theta1d, dtheta1d, ddtheta1d, theta1, dtheta1, theta2, dtheta2, dt_s, gains, robot,
            state[ESTIMATOR_STATE_SIZE:])
    else:
        # The knee-stop evidence is a measurement of the knee, kept under either law:
        # a live switch to the hybrid law starts with what the knee has shown.
        knee_stop_evidence(theta2, dtheta2, dt_s, gains, robot, state[ESTIMATOR_STATE_SIZE:])
        torque, s, error, switching_gain = trajectory_smc_law(
            theta1d, dtheta1d, ddtheta1d, theta1, dtheta1, theta2, dtheta2, gains, robot)
    torque, saturated = clip(torque, torque_limit_nm)
    return torque, s, theta1d, error, switching_gain, theta1, dtheta1, saturated


@kernel
def force_step(state, hip_torque_nm: float, sample: SensorSample, dt_s: float,
               params: ForceParams) -> tuple:
    """Force controller for one sensor sample and the hip torque answering it.

    Parameters
    ----------
    state : ndarray of float64, shape (ESTIMATOR_STATE_SIZE,)
        This controller's estimator state, updated in place.
    hip_torque_nm : float
        Desired hip torque from the trajectory controller (N m).
    sample : SensorSample
        As for :func:`trajectory_step`.
    dt_s : float
        Time since the previous sample (s).
    params : ForceParams

    Returns
    -------
    (spool_m, valve_current_a, s_n, force_measured_n, force_desired_n, p1_pa, p2_pa,
     force_saturated, valve_saturated) : tuple
        ``force_saturated``: F_d was clipped at ``force_limit_n``;
        ``valve_saturated``: the spool command is at +-spool_max_m (the valve
        fully open: the law's area was clipped at valve_max_area_m2).
    """
    gains, est, act, force_limit_n = params
    theta1, dtheta1, theta2, dtheta2, x, dx, ddx, p1, p2 = estimator_update(
        state, sample.piston_m, sample.theta2_rad, sample.p1_pa, sample.p2_pa, dt_s, est, act)
    force_desired, saturated = clip(force_from_torque(hip_torque_nm, theta1, act), force_limit_n)
    dforce_desired = force_rate_update(state, force_desired, dt_s, est)
    spool, current, s, force_measured = force_smc(p1, p2, x, dx, ddx, force_desired,
                                                  dforce_desired, gains, act)
    valve_saturated = abs(spool) >= act.spool_max_m
    return spool, current, s, force_measured, force_desired, p1, p2, saturated, valve_saturated


NO_LIMIT = math.inf
