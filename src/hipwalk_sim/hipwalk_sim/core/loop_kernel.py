"""The compiled closed loop: one run of the cascade on the truth plant.

:func:`simulate` is the loop of :mod:`hipwalk_sim.core.closed_loop` (which
prepares its arguments and documents the order of the kernels); the
vectorised draws (:mod:`hipwalk_sim.core.draws`) run it once per draw. Its
parameters come grouped in the named tuples of the kernels it calls
(:class:`~hipwalk_sim.core.plant.PlantParams`,
:class:`~hipwalk_control.core.cascade.TrajectoryParams`,
:class:`~hipwalk_control.core.cascade.ForceParams`,
:class:`~hipwalk_control.core.cascade.GaitArgs`,
:class:`~hipwalk_sim.core.metrics.MetricParams`) and :class:`RunParams`; the
recording's columns are written through :data:`COL`.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from hipwalk_control.core.cascade import (ForceParams, GaitArgs, SensorSample, TrajectoryParams,
                                          force_step, trajectory_step)
from hipwalk_control.core.gaits import NO_RAMP, shaped_reference
from hipwalk_control.core.kernel import kernel
from hipwalk_control.core.pneumatics import spool_from_current
from hipwalk_sim.core.metrics import (MetricParams, accumulate, metrics_result, new_accumulator,
                                     peak_indicator)
from hipwalk_sim.core.plant import (DTHETA1, P1, P2, SPOOL, THETA1, THETA2, PlantParams,
                                    cylinder_force, plant_advance)
from hipwalk_sim.core.plant_range import plant_in_range
from hipwalk_sim.core.sensors import sample_sensors


class Channels(NamedTuple):
    """Recorded channels (SI units): the column of each in the recording array."""

    t: int               # s, sample time
    theta1d: int         # rad
    theta1: int          # rad, true
    theta2: int          # rad, true
    error: int           # rad, true theta1 - theta1d
    torque: int          # N m, commanded hip torque
    s_traj: int          # rad/s, trajectory sliding variable (from estimates)
    force_desired: int   # N
    force_measured: int  # N, P1 A1 - P2 A2 - Pa Ar from the sampled pressures
    s_force: int         # N, force sliding variable
    spool: int           # m, commanded spool position
    p1: int              # Pa, true chamber pressure
    p2: int              # Pa
    knee_contact: int    # 1 if the knee was on its stop during the period
    dtheta1: int         # rad/s, true
    dtheta1_est: int     # rad/s, estimated
    torque_actual: int   # N m, true cylinder torque at the sample (incl. friction)
    error_measured: int  # rad, the controller's error (measured theta1 - theta1d)
    spool_actual: int    # m, true spool position
    dtheta1d: int        # rad/s, desired rate
    valve_saturated: int  # 1 if the valve command was at its stroke limit


#: Recorded channels, in column order.
CHANNELS = Channels._fields
N_CHANNELS = len(CHANNELS)
#: The column of each channel (``COL.error``); :data:`CH` by name.
COL = Channels(*range(N_CHANNELS))
CH = COL._asdict()


class RunParams(NamedTuple):
    """The run's schedule."""

    n_periods: int   # control periods to run
    n_sub: int       # plant steps per control period
    period_s: float  # control period, s
    ideal: bool      # exact sensors (no noise, no quantisation)


@kernel
def simulate(state, hist, est_traj, est_force, noise, run: RunParams, gait: GaitArgs,
             plant: PlantParams, traj: TrajectoryParams, force: ForceParams, sensors,
             metric: MetricParams, record, metrics) -> None:
    """Run the closed loop; the metrics into ``metrics``, the series into ``record``.

    Parameters
    ----------
    state, hist : ndarray
        Plant state and tube memory (:func:`hipwalk_sim.core.plant.new_plant`), updated.
    est_traj, est_force : ndarray
        The two controllers' states (zeros), updated.
    noise : ndarray, shape (n_periods, 4)
        Standard-normal draws for the four sensors, per period.
    run, gait, plant, traj, force
        The schedule, the gait, the true plant, the two controllers.
    sensors : SensorParamsK
        ``kernel_params(SensorParams)``.
    metric : MetricParams
    record : ndarray, shape (n_periods, N_CHANNELS) or (0, N_CHANNELS)
        The series (columns :data:`COL`); nothing recorded if it has no rows.
    metrics : ndarray, shape (N_METRICS,)
        :data:`hipwalk_sim.core.metrics.METRIC_NAMES`, written.
    """
    recording = record.shape[0] > 0
    period_s = run.period_s
    robot_true, act_true, sim_true = plant
    acc = new_accumulator()
    sine = gait.shape.shape[0] == 0
    failed = 0.0
    k_done = 0
    for k in range(run.n_periods):
        t = k * period_s
        xm, th2m, p1m, p2m = sample_sensors(state, noise[k, 0], noise[k, 1], noise[k, 2],
                                            noise[k, 3], sensors, act_true, run.ideal)
        sample = SensorSample(xm, th2m, p1m, p2m)
        torque, s_traj, th1d, err_meas, _, _, dth1_est, _ = trajectory_step(
            est_traj, t, sample, period_s, gait, NO_RAMP, traj)
        # The desired rate: its zero crossings are the peaks of theta1d.
        if sine:
            dth1d = -gait.amplitude_rad * gait.omega_radps * math.cos(gait.omega_radps * t)
        else:
            dth1d = shaped_reference(t, gait.amplitude_rad, gait.omega_radps, gait.shape)[1]
        spool, current, s_force, f_meas, f_des, _, _, _, valve_saturated = force_step(
            est_force, torque, sample, period_s, force)
        th1 = state[THETA1]
        err = th1 - th1d
        if recording:
            _, tau_act, _, _ = cylinder_force(th1, state[DTHETA1], state[P1], state[P2],
                                              act_true, sim_true)
            record[k, COL.t] = t
            record[k, COL.theta1d] = th1d
            record[k, COL.theta1] = th1
            record[k, COL.theta2] = state[THETA2]
            record[k, COL.error] = err
            record[k, COL.torque] = torque
            record[k, COL.s_traj] = s_traj
            record[k, COL.force_desired] = f_des
            record[k, COL.force_measured] = f_meas
            record[k, COL.s_force] = s_force
            record[k, COL.spool] = spool
            record[k, COL.p1] = state[P1]
            record[k, COL.p2] = state[P2]
            record[k, COL.dtheta1] = state[DTHETA1]
            record[k, COL.dtheta1_est] = dth1_est
            record[k, COL.torque_actual] = tau_act
            record[k, COL.error_measured] = err_meas
            record[k, COL.spool_actual] = state[SPOOL]
            record[k, COL.dtheta1d] = dth1d
            record[k, COL.valve_saturated] = 1.0 if valve_saturated else 0.0
        # The PC sends a valve current; the valve's static map turns it into the
        # spool set-point (as the sim node does with the driver's command).
        spool_set = spool_from_current(current, act_true)
        contact = plant_advance(state, hist, spool_set, run.n_sub, robot_true, act_true,
                                sim_true)
        if recording:
            record[k, COL.knee_contact] = contact
        peak = peak_indicator(t, gait.amplitude_rad, gait.omega_radps, gait.shape)
        accumulate(acc, t, th1d, peak, err, torque, s_traj, s_force, f_des, f_meas,
                   valve_saturated, contact != 0.0, metric)
        k_done = k + 1
        # Leave the run when the plant left its physical range.
        if not plant_in_range(state, act_true):
            failed = 1.0
            break
    metrics_result(acc, failed, k_done * period_s, metrics)
