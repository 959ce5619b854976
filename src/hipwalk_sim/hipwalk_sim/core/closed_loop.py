"""Offline closed loop: the full cascade at the control rate on the truth plant.

Every control period (1 ms, zero-order hold):

1. sample the sensors of the plant (:func:`hipwalk_sim.core.plant.sample_sensors`:
   quantised, noisy piston position, knee angle, pressures);
2. trajectory controller (:func:`hipwalk_control.core.cascade.trajectory_step`:
   estimator -> trajectory SMC -> hip torque);
3. force controller (:func:`hipwalk_control.core.cascade.force_step`: estimator
   -> eq 29 torque -> force -> Fd' -> force SMC -> spool command);
4. the valve current goes through the valve's static map
   (:func:`hipwalk_control.core.pneumatics.spool_from_current`) and the plant
   integrates one period with that spool set-point held
   (:func:`hipwalk_sim.core.plant.plant_advance`), as the sim node does.

These are the very kernels the ROS nodes call, in the same order.

Public interface
----------------
* :func:`run_closed_loop` -> :class:`SimResult` (time series as numpy arrays
  in ``series``, keyed by :data:`CHANNELS`, and the metrics).
* :func:`compute_metrics` (numpy, from a time series) and the same metrics
  computed online inside the kernel (``SimResult.metrics``): see
  :data:`METRIC_NAMES`.
* :func:`draw_parameters` and :func:`run_draws`: the vectorised mode, N plant
  parameter draws (masses, inertias, friction, supply pressure) simulated at
  once (numba ``prange`` over draws, each a scalar closed loop), metric
  arrays out. The controller keeps the nominal parameters (that is the
  robustness question); all draws share the sensor-noise sequence (common
  random numbers), so N identical draws reproduce the single run.

Metric definitions (after the settling time unless said otherwise; the error
is the *true* tracking error theta1 - theta1d of the plant):

``rms_error_rad``, ``max_error_rad``
    RMS and max |theta1 - theta1d|.
``rms_force_error_n``
    RMS of F_d - F_measured (F_measured = P1 A1 - P2 A2 - Pa Ar from the
    sampled pressures, the force the controller sees).
``peak_torque_nm``
    max |commanded hip torque|.
``t_reach_traj_s``, ``t_reach_force_s``
    Over the whole run: the time from which on |s| stays inside its boundary
    layer (Phi of gains.yaml) to the end; 0 if always inside, NaN if outside
    at the last sample.
``error_pos_peak_rad``, ``error_neg_peak_rad``
    Mean |error| at the positive / negative peaks of theta1d (the sample
    nearest each zero crossing of theta1d'). The negative peak is the leg
    swung back, knee locked on its stop (docs/MODEL.md §7).
``knee_impacts``, ``knee_impacts_after_settle``
    Number of contact onsets of the knee stop (a period with contact after
    one without; the first period counts if it starts in contact).
``failed``, ``t_end_s``
    1 if the run stopped early (piston outside its stroke, a chamber
    pressure below 10 % of ambient, or a non-finite state) and the time
    reached.

The commands are clipped at ``limits.hip_torque_nm`` and ``limits.force_n``
as in the nodes.

Sensor resolution (docs/MODEL.md §8): what the rig needs
-----------------------------------------------------
Measured with this module (10 s runs, settle 2 s, mean of seeds 1-3,
gains.yaml, sensor noise of sim.yaml; ``offline_sim --set
sensors.adc_bits=N``):

::

    ADC bits   RMS / max error (rad)        RMS force error (N)   peak torque (N m)
               stroll      | average        stroll | average      stroll | average
    6          .0088/.028  | .0107/.028     14.2   | 16.5         2.7    | 2.7
    8          .0064/.017  | .0056/.016      6.6   |  6.5         1.8    | 1.6
    10         .0058/.012  | .0045/.011      2.0   |  1.5         1.3    | 1.0
    12         .0059/.012  | .0045/.010      0.9   |  1.2         1.0    | 1.0
    ideal      .0059/.012  | .0045/.011      0.5   |  0.9         0.9    | 0.9

So the paper's 10-bit Arduino ADC is enough for the trajectory (its
residual error, ~0.3 deg RMS, comes from the actuator: friction, valve and
tube dynamics, knee stop); 8 bits cost about 25 % more error and a noisier
force; 12 bits are needed to bring the force error near the ideal-sensor
value. The noise levels of sim.yaml matter less than the quantisation at
10 bits.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numba
import numpy as np

from hipwalk_control.core.cascade import (TRAJECTORY_STATE_SIZE, force_step, new_trajectory_state,
                                     trajectory_step)
from hipwalk_control.core.estimator import new_estimator_state
from hipwalk_control.core.gaits import NO_RAMP, gait_kernel_args, shaped_reference
from hipwalk_control.core.kernel import kernel, parallel_kernel, prange
from hipwalk_control.core.params import (ActuatorParams, Config, ConfigError, Gait, RobotParams,
                                    kernel_params, replace)
from hipwalk_control.core.pneumatics import spool_from_current
from hipwalk_sim.core.plant import (DSPOOL, DTHETA1, P1, P2, SPOOL, THETA1, THETA2, cylinder_force,
                               new_plant, plant_advance, plant_in_range, sample_sensors)

#: Recorded channels, one column each of the recording array (SI units).
CHANNELS = (
    "t",                # s, sample time
    "theta1d",          # rad
    "theta1",           # rad, true
    "theta2",           # rad, true
    "error",            # rad, true theta1 - theta1d
    "torque",           # N m, commanded hip torque
    "s_traj",           # rad/s, trajectory sliding variable (from estimates)
    "force_desired",    # N
    "force_measured",   # N, P1 A1 - P2 A2 - Pa Ar from the sampled pressures
    "s_force",          # N, force sliding variable
    "spool",            # m, commanded spool position
    "p1",               # Pa, true chamber pressure
    "p2",               # Pa
    "knee_contact",     # 1 if the knee was on its stop during the period
    "dtheta1",          # rad/s, true
    "dtheta1_est",      # rad/s, estimated
    "torque_actual",    # N m, true cylinder torque at the sample (incl. friction)
    "error_measured",   # rad, the controller's error (measured theta1 - theta1d)
    "spool_actual",     # m, true spool position
    "dtheta1d",         # rad/s, desired rate
)
CH = {name: index for index, name in enumerate(CHANNELS)}
N_CHANNELS = len(CHANNELS)

#: Metrics, in the order of the kernel's metrics array.
METRIC_NAMES = (
    "rms_error_rad", "max_error_rad", "rms_force_error_n", "peak_torque_nm",
    "t_reach_traj_s", "t_reach_force_s", "error_pos_peak_rad", "error_neg_peak_rad",
    "knee_impacts", "knee_impacts_after_settle", "failed", "t_end_s",
)
N_METRICS = len(METRIC_NAMES)

#: Plant parameters the vectorised mode draws: name -> config section holding it.
DRAW_FIELDS = {
    "upper_mass_kg": "robot",
    "lower_mass_kg": "robot",
    "upper_inertia_kgm2": "robot",
    "lower_inertia_kgm2": "robot",
    "viscous_friction_nspm": "actuator",
    "coulomb_friction_n": "actuator",
    "supply_pressure_pa": "actuator",
}
_DRAW_NAMES = tuple(DRAW_FIELDS)


def _field_index(cls: type, name: str) -> int:
    # kernel_params keeps the dataclass field order (all fields of these two
    # classes are floats, so none is dropped or renamed).
    return [f.name for f in dataclasses.fields(cls)].index(name)


_I_M1 = _field_index(RobotParams, "upper_mass_kg")
_I_M2 = _field_index(RobotParams, "lower_mass_kg")
_I_I1 = _field_index(RobotParams, "upper_inertia_kgm2")
_I_I2 = _field_index(RobotParams, "lower_inertia_kgm2")
_I_BETA = _field_index(ActuatorParams, "viscous_friction_nspm")
_I_FC = _field_index(ActuatorParams, "coulomb_friction_n")
_I_PS = _field_index(ActuatorParams, "supply_pressure_pa")

if numba.config.DISABLE_JIT:
    def _with_item(tup, index, value):
        """Copy of the NamedTuple ``tup`` with item ``index`` replaced (plain Python)."""
        return tup._replace(**{tup._fields[index]: value})
else:
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def _with_item(typingctx, tup, index, value):
        """Copy of the homogeneous NamedTuple ``tup`` with item ``index`` replaced.

        numba cannot call ``_replace`` nor the dynamically built NamedTuple
        classes of params.kernel_params; inserting the value into the LLVM
        aggregate keeps the tuple's type (so the kernels see the same
        parameter type for every draw).
        """
        if not isinstance(index, types.IntegerLiteral):
            return None
        position = index.literal_value

        def codegen(context, builder, signature, args):
            aggregate, _, new_value = args
            new_value = context.cast(builder, new_value, signature.args[2],
                                     signature.return_type[position])
            return builder.insert_value(aggregate, new_value, position)

        return tup(tup, index, value), codegen


# ----------------------------------------------------------------------------
# The kernel
# ----------------------------------------------------------------------------

@kernel
def _simulate(state, hist, est_traj, est_force, noise, n_periods: int, n_sub: int,
              period_s: float, settle_s: float, amplitude_rad: float, omega_radps: float,
              shape, ideal: bool, traj_phi: float, force_phi: float, torque_limit_nm: float,
              force_limit_n: float, robot_true, act_true, sim_true, robot_ctrl, act_ctrl, traj_gains, force_gains,
              est, sensors, record, metrics) -> None:
    recording = record.shape[0] > 0
    n_settled = 0
    sum_e2 = 0.0
    max_e = 0.0
    sum_f2 = 0.0
    peak_tau = 0.0
    last_out_traj = -1
    last_out_force = -1
    pos_sum = 0.0
    pos_n = 0
    neg_sum = 0.0
    neg_n = 0
    impacts = 0
    impacts_settled = 0
    prev_contact = 0.0
    prev_cos = 0.0
    prev_err = 0.0
    prev_th1d = 0.0
    failed = 0.0
    k_done = 0
    for k in range(n_periods):
        t = k * period_s
        xm, th2m, p1m, p2m = sample_sensors(state, noise[k, 0], noise[k, 1], noise[k, 2],
                                            noise[k, 3], sensors, act_true, ideal)
        torque, s_traj, th1d, err_meas, _, _, dth1_est, _ = trajectory_step(
            est_traj, t, xm, th2m, p1m, p2m, period_s, amplitude_rad, omega_radps, shape,
            NO_RAMP, torque_limit_nm, traj_gains, robot_ctrl, est, act_ctrl)
        sine = shape.shape[0] == 0
        # The desired rate: its zero crossings are the peaks of theta1d.
        if sine:
            dth1d = -amplitude_rad * omega_radps * math.cos(omega_radps * t)
        else:
            dth1d = shaped_reference(t, amplitude_rad, omega_radps, shape)[1]
        spool, current, s_force, f_meas, f_des, _, _, _, _ = force_step(
            est_force, torque, xm, th2m, p1m, p2m, period_s, force_limit_n, force_gains, est,
            act_ctrl)
        th1 = state[THETA1]
        err = th1 - th1d
        if recording:
            _, tau_act, _, _ = cylinder_force(th1, state[DTHETA1], state[P1], state[P2],
                                              act_true, sim_true)
            record[k, 0] = t
            record[k, 1] = th1d
            record[k, 2] = th1
            record[k, 3] = state[THETA2]
            record[k, 4] = err
            record[k, 5] = torque
            record[k, 6] = s_traj
            record[k, 7] = f_des
            record[k, 8] = f_meas
            record[k, 9] = s_force
            record[k, 10] = spool
            record[k, 11] = state[P1]
            record[k, 12] = state[P2]
            record[k, 14] = state[DTHETA1]
            record[k, 15] = dth1_est
            record[k, 16] = tau_act
            record[k, 17] = err_meas
            record[k, 18] = state[SPOOL]
            record[k, 19] = dth1d
        # The PC sends a valve current; the valve's static map turns it into the
        # spool set-point (as the sim node does with the driver's command).
        spool_set = spool_from_current(current, act_true)
        contact = plant_advance(state, hist, spool_set, n_sub, robot_true, act_true, sim_true)
        if recording:
            record[k, 13] = contact
        # Online metrics (same definitions as compute_metrics).
        settled = t >= settle_s
        if abs(s_traj) > traj_phi:
            last_out_traj = k
        if abs(s_force) > force_phi:
            last_out_force = k
        if settled:
            n_settled += 1
            sum_e2 += err * err
            if abs(err) > max_e:
                max_e = abs(err)
            df = f_des - f_meas
            sum_f2 += df * df
            if abs(torque) > peak_tau:
                peak_tau = abs(torque)
        if contact != 0.0 and prev_contact == 0.0:
            impacts += 1
            if settled:
                impacts_settled += 1
        prev_contact = contact
        c = math.cos(omega_radps * t) if sine else dth1d
        if k > 0 and (c > 0.0) != (prev_cos > 0.0):
            # A peak of theta1d lies between the two samples: take the nearer.
            if abs(c) <= abs(prev_cos):
                pk_t, pk_err, pk_th1d = t, err, th1d
            else:
                pk_t, pk_err, pk_th1d = t - period_s, prev_err, prev_th1d
            if pk_t >= settle_s:
                if pk_th1d > 0.0:
                    pos_sum += abs(pk_err)
                    pos_n += 1
                else:
                    neg_sum += abs(pk_err)
                    neg_n += 1
        prev_cos = c
        prev_err = err
        prev_th1d = th1d
        k_done = k + 1
        # Leave the run when the plant left its physical range.
        if not plant_in_range(state, act_true):
            failed = 1.0
            break
    nan = math.nan
    metrics[0] = math.sqrt(sum_e2 / n_settled) if n_settled > 0 else nan
    metrics[1] = max_e if n_settled > 0 else nan
    metrics[2] = math.sqrt(sum_f2 / n_settled) if n_settled > 0 else nan
    metrics[3] = peak_tau if n_settled > 0 else nan
    metrics[4] = nan if last_out_traj == k_done - 1 else (last_out_traj + 1) * period_s
    metrics[5] = nan if last_out_force == k_done - 1 else (last_out_force + 1) * period_s
    metrics[6] = pos_sum / pos_n if pos_n > 0 else nan
    metrics[7] = neg_sum / neg_n if neg_n > 0 else nan
    metrics[8] = impacts
    metrics[9] = impacts_settled
    metrics[10] = failed
    metrics[11] = k_done * period_s
    if failed != 0.0:
        # Errors of a run that blew up are meaningless: flag them.
        for i in range(8):
            metrics[i] = nan


@kernel
def _run_single(state, hist, est_traj, est_force, noise, n_periods, n_sub, period_s, settle_s,
                amplitude_rad, omega_radps, shape, ideal, traj_phi, force_phi, torque_limit_nm,
                force_limit_n, robot_true, act_true, sim_true, robot_ctrl, act_ctrl, traj_gains,
                force_gains, est, sensors, record, metrics) -> None:
    _simulate(state, hist, est_traj, est_force, noise, n_periods, n_sub, period_s, settle_s,
              amplitude_rad, omega_radps, shape, ideal, traj_phi, force_phi, torque_limit_nm,
              force_limit_n, robot_true, act_true,
              sim_true, robot_ctrl, act_ctrl, traj_gains, force_gains, est, sensors, record,
              metrics)


@parallel_kernel
def _run_many(draws, state0, hist0, est_size, noise, n_periods, n_sub, period_s, settle_s,
              amplitude_rad, omega_radps, shape, ideal, traj_phi, force_phi, torque_limit_nm,
              force_limit_n, robot_true, act_true, sim_true, robot_ctrl, act_ctrl, traj_gains,
              force_gains, est, sensors, out) -> None:
    for i in prange(draws.shape[0]):
        robot_i = _with_item(robot_true, _I_M1, draws[i, 0])
        robot_i = _with_item(robot_i, _I_M2, draws[i, 1])
        robot_i = _with_item(robot_i, _I_I1, draws[i, 2])
        robot_i = _with_item(robot_i, _I_I2, draws[i, 3])
        act_i = _with_item(act_true, _I_BETA, draws[i, 4])
        act_i = _with_item(act_i, _I_FC, draws[i, 5])
        act_i = _with_item(act_i, _I_PS, draws[i, 6])
        state = state0.copy()
        hist = hist0.copy()
        est_traj = np.zeros(est_size)
        est_force = np.zeros(est_size)
        record = np.empty((0, N_CHANNELS))
        metrics = np.empty(N_METRICS)
        _simulate(state, hist, est_traj, est_force, noise, n_periods, n_sub, period_s, settle_s,
                  amplitude_rad, omega_radps, shape, ideal, traj_phi, force_phi, torque_limit_nm,
                  force_limit_n, robot_i, act_i,
                  sim_true, robot_ctrl, act_ctrl, traj_gains, force_gains, est, sensors, record,
                  metrics)
        for j in range(N_METRICS):
            out[i, j] = metrics[j]


# ----------------------------------------------------------------------------
# Python layer
# ----------------------------------------------------------------------------

def resolve_gait(cfg: Config, name: str | None = None, omega_radps: float | None = None,
                 amplitude_rad: float | None = None) -> Gait:
    """The gait to run: a named one of gaits.yaml, optionally with omega/amplitude overridden.

    Parameters
    ----------
    cfg : Config
    name : str, optional
        stroll | average | brisk | custom | passive (default: gait.name of the YAML).
    omega_radps, amplitude_rad : float, optional
        Overrides (rad/s, rad); any override makes the gait "custom".

    Returns
    -------
    Gait

    Raises
    ------
    ConfigError
        Unknown name or invalid values.
    """
    gait = cfg.gaits.get(name)
    if omega_radps is None and amplitude_rad is None:
        return gait
    # The shape (of the passive gait) is kept; only its scale or speed changes.
    return Gait("custom",
                gait.amplitude_rad if amplitude_rad is None else float(amplitude_rad),
                gait.omega_radps if omega_radps is None else float(omega_radps),
                fourier=gait.fourier)


def controller_gains(cfg: Config, model_error: bool = True):
    """Trajectory gains with the model error of gains.yaml (True) or an exact model (False)."""
    if model_error:
        return cfg.trajectory
    return replace(cfg.trajectory, mass_factor=1.0, coriolis_factor=1.0, gravity_factor=1.0)


@dataclass(frozen=True)
class SimResult:
    """Result of :func:`run_closed_loop`.

    Attributes
    ----------
    series : dict of str -> ndarray
        One array per :data:`CHANNELS` entry, length = number of control periods.
    metrics : dict of str -> float
        :data:`METRIC_NAMES`, computed online in the kernel.
    gait : Gait
    options : dict
        The run's options (duration, settle, knee stop, model error, ...).
    """

    series: dict
    metrics: dict
    gait: Gait
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class _Prepared:
    state: np.ndarray
    hist: np.ndarray
    noise: np.ndarray
    n_periods: int
    n_sub: int
    period_s: float
    settle_s: float
    gait: Gait
    ideal: bool
    args: tuple       # limits, then kernel tuples: robot, act, sim, robot_ctrl, act_ctrl, traj, force, est, sensors
    traj_phi: float
    force_phi: float
    options: dict


def _plant_params(cfg: Config, overrides: dict | None) -> tuple[RobotParams, ActuatorParams]:
    # The plant's true robot and actuator parameters: nominal, or with some
    # DRAW_FIELDS replaced (the controller keeps the nominal ones).
    if not overrides:
        return cfg.robot, cfg.actuator
    unknown = [name for name in overrides if name not in DRAW_FIELDS]
    if unknown:
        raise ValueError(f"plant_overrides: unknown parameter(s) {', '.join(unknown)}; "
                         f"expected some of {', '.join(_DRAW_NAMES)}")
    robot = {k: float(v) for k, v in overrides.items() if DRAW_FIELDS[k] == "robot"}
    act = {k: float(v) for k, v in overrides.items() if DRAW_FIELDS[k] == "actuator"}
    return replace(cfg.robot, **robot), replace(cfg.actuator, **act)


def _prepare(cfg: Config, gait: Gait | str | None, duration_s: float, settle_s: float,
             knee_stop: bool | None, model_error: bool, ideal_sensors: bool,
             seed: int | None, initial_theta1_rad: float | None,
             plant_overrides: dict | None = None) -> _Prepared:
    if not isinstance(cfg, Config):
        raise ValueError(f"cfg must be a params.Config, got {type(cfg).__name__}")
    if gait is None or isinstance(gait, str):
        gait = resolve_gait(cfg, gait)
    if not isinstance(gait, Gait):
        raise ValueError(f"gait must be a params.Gait or a gait name, got {type(gait).__name__}")
    duration_s = float(duration_s)
    settle_s = float(settle_s)
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration must be > 0 s, got {duration_s!r}")
    if not (math.isfinite(settle_s) and settle_s >= 0.0):
        raise ValueError(f"settling time must be >= 0 s, got {settle_s!r}")
    period_s = cfg.control.period_s
    step_s = cfg.sim.step_s
    n_sub = int(round(period_s / step_s))
    if n_sub < 1 or abs(n_sub * step_s - period_s) > 1e-9 * period_s:
        raise ConfigError(f"sim.step_s = {step_s} s must divide the control period "
                          f"{period_s} s into whole steps")
    n_periods = int(round(duration_s / period_s))
    if n_periods < 1:
        raise ValueError(f"duration {duration_s} s is shorter than one control period")
    sim = cfg.sim if knee_stop is None else replace(cfg.sim, knee_stop_enabled=bool(knee_stop))
    theta1_0 = 0.0 if initial_theta1_rad is None else float(initial_theta1_rad)
    # Start at rest on the desired path's start (theta1d(0) = 0), knee straight.
    state, hist = new_plant(cfg.robot, cfg.actuator, sim, theta1_rad=theta1_0)
    seed = cfg.sim.seed if seed is None else int(seed)
    noise = np.random.default_rng(seed).standard_normal((n_periods, 4))
    gains = controller_gains(cfg, model_error)
    plant_robot, plant_act = _plant_params(cfg, plant_overrides)
    args = (float(cfg.limits.hip_torque_nm), float(cfg.limits.force_n),
            kernel_params(plant_robot), kernel_params(plant_act), kernel_params(sim),
            kernel_params(cfg.robot), kernel_params(cfg.actuator), kernel_params(gains),
            kernel_params(cfg.force), kernel_params(cfg.estimator), kernel_params(cfg.sensors))
    options = dict(duration_s=n_periods * period_s, settle_s=settle_s,
                   knee_stop=bool(sim.knee_stop_enabled), model_error=bool(model_error),
                   ideal_sensors=bool(ideal_sensors), seed=seed, step_s=step_s,
                   period_s=period_s)
    return _Prepared(state, hist, noise, n_periods, n_sub, period_s, settle_s, gait,
                     bool(ideal_sensors), args, cfg.trajectory.boundary_layer_radps,
                     cfg.force.boundary_layer_n, options)


def run_closed_loop(cfg: Config, gait: Gait | str | None = None, duration_s: float = 10.0,
                    settle_s: float = 2.0, knee_stop: bool | None = None,
                    model_error: bool = True, ideal_sensors: bool = False,
                    seed: int | None = None, initial_theta1_rad: float | None = None,
                    plant_overrides: dict | None = None) -> SimResult:
    """Simulate the full cascade on the truth plant.

    Parameters
    ----------
    cfg : Config
        Configuration (:func:`hipwalk_control.core.config.load_config`).
    gait : Gait or str, optional
        The gait (default: the YAML's selected gait); see :func:`resolve_gait`.
    duration_s : float
        Simulated time (s).
    settle_s : float
        Metrics ignore the first ``settle_s`` seconds (s).
    knee_stop : bool, optional
        Override ``sim.knee_stop_enabled``.
    model_error : bool
        True: the controller's model factors of gains.yaml (eqs 26-28);
        False: factors 1.0 (exact reduced model).
    ideal_sensors : bool
        True: exact measurements (no noise, no quantisation).
    seed : int, optional
        Sensor-noise seed (default ``sim.seed``).
    initial_theta1_rad : float, optional
        Initial hip angle (rad, default 0, at rest).
    plant_overrides : dict of str -> float, optional
        True plant values of some :data:`DRAW_FIELDS` parameters (SI units);
        the controller keeps the nominal ones.

    Returns
    -------
    SimResult
    """
    prep = _prepare(cfg, gait, duration_s, settle_s, knee_stop, model_error, ideal_sensors,
                    seed, initial_theta1_rad, plant_overrides)
    record = np.zeros((prep.n_periods, N_CHANNELS))
    metrics = np.empty(N_METRICS)
    state = prep.state.copy()
    hist = prep.hist.copy()
    amplitude, omega, shape = gait_kernel_args(prep.gait)
    _run_single(state, hist, new_trajectory_state(), new_estimator_state(), prep.noise,
                prep.n_periods, prep.n_sub, prep.period_s, prep.settle_s,
                amplitude, omega, shape, prep.ideal, prep.traj_phi,
                prep.force_phi, *prep.args, record, metrics)
    n_done = int(round(metrics[METRIC_NAMES.index("t_end_s")] / prep.period_s))
    series = {name: record[:n_done, i].copy() for i, name in enumerate(CHANNELS)}
    return SimResult(series=series, metrics=dict(zip(METRIC_NAMES, map(float, metrics))),
                     gait=prep.gait, options=prep.options)


def draw_parameters(cfg: Config, n: int, spread: float = 0.2, seed: int | None = None
                    ) -> dict[str, np.ndarray]:
    """N uniform draws of the plant parameters of :data:`DRAW_FIELDS` around nominal.

    Parameters
    ----------
    cfg : Config
    n : int
        Number of draws (>= 1).
    spread : float
        Relative half-width: each value is nominal * U(1 - spread, 1 + spread).
    seed : int, optional
        Seed of the numpy Generator (default ``sim.seed``).

    Returns
    -------
    dict of str -> ndarray, shape (n,)
    """
    n = int(n)
    if n < 1:
        raise ValueError(f"number of draws must be >= 1, got {n}")
    if not 0.0 <= spread < 1.0:
        raise ValueError(f"spread must be in [0, 1), got {spread!r}")
    rng = np.random.default_rng(cfg.sim.seed if seed is None else seed)
    out = {}
    for name, section in DRAW_FIELDS.items():
        nominal = getattr(getattr(cfg, section), name)
        out[name] = nominal * rng.uniform(1.0 - spread, 1.0 + spread, n)
    # Keep the supply above ambient (validity of the pneumatic model).
    floor = 1.05 * cfg.actuator.ambient_pressure_pa
    out["supply_pressure_pa"] = np.maximum(out["supply_pressure_pa"], floor)
    return out


def nominal_draws(cfg: Config, n: int) -> dict[str, np.ndarray]:
    """N identical draws, all at the nominal parameters."""
    return {name: np.full(int(n), float(getattr(getattr(cfg, section), name)))
            for name, section in DRAW_FIELDS.items()}


def run_draws(cfg: Config, draws: dict[str, np.ndarray], gait: Gait | str | None = None,
              duration_s: float = 10.0, settle_s: float = 2.0, knee_stop: bool | None = None,
              model_error: bool = True, ideal_sensors: bool = False,
              seed: int | None = None) -> dict[str, np.ndarray]:
    """Vectorised mode: one closed loop per parameter draw, in parallel.

    Parameters
    ----------
    cfg : Config
    draws : dict of str -> array_like
        One array of length N per :data:`DRAW_FIELDS` name (plant values,
        SI units); see :func:`draw_parameters`.
    gait, duration_s, settle_s, knee_stop, model_error, ideal_sensors, seed
        As :func:`run_closed_loop`.

    Returns
    -------
    dict of str -> ndarray, shape (N,)
        One array per :data:`METRIC_NAMES` entry.
    """
    missing = [name for name in _DRAW_NAMES if name not in draws]
    unknown = [name for name in draws if name not in DRAW_FIELDS]
    if missing or unknown:
        raise ValueError(f"draws: missing {missing}, unknown {unknown}")
    columns = [np.asarray(draws[name], dtype=float).ravel() for name in _DRAW_NAMES]
    n = columns[0].size
    if n < 1 or any(c.size != n for c in columns):
        raise ValueError("draws: all arrays must have the same length >= 1")
    values = np.ascontiguousarray(np.column_stack(columns))
    if not np.all(np.isfinite(values)) or np.any(values[:, :4] <= 0.0) \
            or np.any(values[:, 4:6] < 0.0) \
            or np.any(values[:, 6] <= cfg.actuator.ambient_pressure_pa):
        raise ValueError("draws: masses and inertias must be > 0, friction >= 0, "
                         "supply above ambient")
    prep = _prepare(cfg, gait, duration_s, settle_s, knee_stop, model_error, ideal_sensors,
                    seed, None)
    out = np.empty((n, N_METRICS))
    # Hand the draws out one at a time (dynamic scheduling): draws differ in
    # cost and the cores may be shared, so equal static chunks leave a thread idle.
    amplitude, omega, shape = gait_kernel_args(prep.gait)
    with numba.parallel_chunksize(1):
        # Every estimator gets the trajectory controller's (longer) state size.
        _run_many(values, prep.state, prep.hist, TRAJECTORY_STATE_SIZE,
                  prep.noise, prep.n_periods, prep.n_sub, prep.period_s, prep.settle_s,
                  amplitude, omega, shape, prep.ideal, prep.traj_phi,
                  prep.force_phi, *prep.args, out)
    return {name: out[:, i].copy() for i, name in enumerate(METRIC_NAMES)}


# ----------------------------------------------------------------------------
# Metrics from a time series (numpy; independent of the kernel's online sums)
# ----------------------------------------------------------------------------

class TrackingMetrics:
    """The metrics of :data:`METRIC_NAMES`, accumulated over a series fed in chunks.

    Memory does not grow with the run: each :meth:`add` folds a chunk of
    consecutive samples (in time order) into running sums, maxima and
    counts, and carries only the last sample over, so that a zero crossing
    of theta1d' or a knee-stop onset across two chunks is counted once.
    One chunk holding the whole series gives :func:`compute_metrics`
    exactly; other chunkings agree to rounding.

    Parameters
    ----------
    settle_s : float
        Settling time, s.
    traj_phi, force_phi : float
        Boundary layers of the trajectory (rad/s) and force (N) SMC.
    period_s : float
        Control period, s.
    omega_radps : float
        Gait frequency, rad/s (the peaks of theta1d).
    """

    def __init__(self, settle_s: float, traj_phi: float, force_phi: float, period_s: float,
                 omega_radps: float) -> None:
        self._settle_s, self._period_s, self._omega = settle_s, period_s, omega_radps
        self._phi = {"s_traj": traj_phi, "s_force": force_phi}
        # Reach time per sliding variable: 0.0 never outside; NaN outside at the last sample.
        self._reach = {"s_traj": 0.0, "s_force": 0.0}
        self._settled = 0
        self._sum_e2 = self._sum_df2 = 0.0
        self._max_e = self._max_torque = -math.inf
        self._peaks = {True: [0.0, 0], False: [0.0, 0]}   # theta1d > 0: [sum |e|, count]
        self._impacts = self._impacts_after = 0
        self._last: dict[str, float] | None = None        # the previous chunk's last sample
        self._t_end = 0.0

    def add(self, series: dict) -> "TrackingMetrics":
        """Fold the next chunk of samples in.

        Parameters
        ----------
        series : dict of str -> ndarray, shape (n,)
            t (s), theta1d (rad), error (rad), torque (N m), s_traj (rad/s),
            s_force (N), force_desired (N), force_measured (N), knee_contact
            (1 in contact), for samples after every sample of earlier chunks.

        Returns
        -------
        TrackingMetrics
            ``self``.
        """
        t = np.asarray(series["t"], dtype=float)
        if t.size == 0:
            return self
        err = np.asarray(series["error"], dtype=float)
        th1d = np.asarray(series["theta1d"], dtype=float)
        contact = np.asarray(series["knee_contact"]) != 0.0
        settled = t >= self._settle_s
        if np.any(settled):
            e = err[settled]
            df = (np.asarray(series["force_desired"])
                  - np.asarray(series["force_measured"]))[settled]
            self._settled += int(e.size)
            self._sum_e2 += float(np.sum(e ** 2))
            self._sum_df2 += float(np.sum(df ** 2))
            self._max_e = max(self._max_e, float(np.max(np.abs(e))))
            self._max_torque = max(self._max_torque,
                                   float(np.max(np.abs(np.asarray(series["torque"])[settled]))))
        for key, phi in self._phi.items():
            outside = np.flatnonzero(np.abs(np.asarray(series[key])) > phi)
            if outside.size:
                last = outside[-1]
                self._reach[key] = math.nan if last == t.size - 1 else float(t[last + 1])
            elif math.isnan(self._reach[key]):
                self._reach[key] = float(t[0])  # the previous chunk ended outside
        # Peaks of theta1d = -A sin(wt): zero crossings of cos(wt), nearest sample.
        # The previous chunk's last sample goes first, for a crossing between chunks.
        if self._last is not None:
            t_x = np.concatenate(([self._last["t"]], t))
            err_x = np.concatenate(([self._last["error"]], err))
            th1d_x = np.concatenate(([self._last["theta1d"]], th1d))
        else:
            t_x, err_x, th1d_x = t, err, th1d
        c = np.cos(self._omega * t_x)
        positive = c > 0.0
        crossings = np.flatnonzero(positive[1:] != positive[:-1]) + 1
        nearest = np.where(np.abs(c[crossings]) <= np.abs(c[crossings - 1]), crossings,
                           crossings - 1)
        nearest = nearest[t_x[nearest] >= self._settle_s]
        for sign, index in ((True, nearest[th1d_x[nearest] > 0.0]),
                            (False, nearest[th1d_x[nearest] <= 0.0])):
            self._peaks[sign][0] += float(np.sum(np.abs(err_x[index])))
            self._peaks[sign][1] += int(index.size)
        before = np.concatenate(([bool(self._last and self._last["contact"])], contact[:-1]))
        onsets = np.flatnonzero(contact & ~before)
        self._impacts += int(onsets.size)
        self._impacts_after += int(np.count_nonzero(t[onsets] >= self._settle_s))
        self._last = {"t": float(t[-1]), "error": float(err[-1]), "theta1d": float(th1d[-1]),
                      "contact": bool(contact[-1])}
        self._t_end = float(t[-1] + self._period_s)
        return self

    def result(self) -> dict[str, float]:
        """The metrics so far (as :func:`compute_metrics`)."""
        nan = math.nan
        out: dict[str, float] = {}
        if self._settled:
            out["rms_error_rad"] = math.sqrt(self._sum_e2 / self._settled)
            out["max_error_rad"] = self._max_e
            out["rms_force_error_n"] = math.sqrt(self._sum_df2 / self._settled)
            out["peak_torque_nm"] = self._max_torque
        else:
            for name in ("rms_error_rad", "max_error_rad", "rms_force_error_n", "peak_torque_nm"):
                out[name] = nan
        out["t_reach_traj_s"] = self._reach["s_traj"]
        out["t_reach_force_s"] = self._reach["s_force"]
        for name, sign in (("error_pos_peak_rad", True), ("error_neg_peak_rad", False)):
            total, count = self._peaks[sign]
            out[name] = total / count if count else nan
        out["knee_impacts"] = float(self._impacts)
        out["knee_impacts_after_settle"] = float(self._impacts_after)
        out["failed"] = 0.0
        out["t_end_s"] = self._t_end
        return out


def compute_metrics(series: dict, settle_s: float, traj_phi: float, force_phi: float,
                    period_s: float, omega_radps: float) -> dict[str, float]:
    """The metrics of :data:`METRIC_NAMES` from a recorded time series.

    Parameters
    ----------
    series : dict of str -> ndarray
        ``SimResult.series`` (at least t, theta1d, error, torque, s_traj,
        s_force, force_desired, force_measured, knee_contact).
    settle_s : float
        Settling time (s).
    traj_phi, force_phi : float
        Boundary layers of the trajectory (rad/s) and force (N) SMC.
    period_s : float
        Control period (s).
    omega_radps : float
        Gait frequency (rad/s), for the peaks of theta1d.

    Returns
    -------
    dict of str -> float
        As the module docstring; ``failed`` and ``t_end_s`` describe the
        series only (0 and its length). Reach times come from the sample
        times, not the index, so a series with missing samples (a recorded
        graph run) gets the right time.
    """
    return TrackingMetrics(settle_s, traj_phi, force_phi, period_s, omega_radps).add(
        series).result()
