"""Offline closed loop: the full cascade at the control rate on the truth plant.

Every control period (1 ms, zero-order hold):

1. sample the sensors of the plant (:func:`hipwalk_sim.core.sensors.sample_sensors`:
   quantised, noisy piston position, knee angle, pressures);
2. trajectory controller (:func:`hipwalk_control.core.cascade.trajectory_step`:
   estimator -> trajectory SMC -> hip torque);
3. force controller (:func:`hipwalk_control.core.cascade.force_step`: estimator
   -> eq 29 torque -> force -> Fd' -> force SMC -> spool command);
4. the valve current goes through the valve's static map
   (:func:`hipwalk_control.core.pneumatics.spool_from_current`) and the plant
   integrates one period with that spool set-point held
   (:func:`hipwalk_sim.core.plant.plant_advance`), as the sim node does.

These are the very kernels the ROS nodes call, in the same order; the loop
itself is :func:`hipwalk_sim.core.loop_kernel.simulate`.

Public interface
----------------
* :func:`run_closed_loop` -> :class:`SimResult` (time series as numpy arrays
  in ``series``, keyed by :data:`~hipwalk_sim.core.loop_kernel.CHANNELS`, and
  the metrics of :mod:`hipwalk_sim.core.metrics`, computed as the loop runs by
  the very code that computes them from a recorded series).
* :mod:`hipwalk_sim.core.draws`: the vectorised mode, N plant parameter draws
  of :data:`DRAW_FIELDS`, simulated at once.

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

import math
from dataclasses import dataclass, field

import numpy as np

from hipwalk_control.core.cascade import (ForceParams, GaitArgs, TrajectoryParams, force_params,
                                          gait_args, new_trajectory_state)
from hipwalk_control.core.estimator import new_estimator_state
from hipwalk_control.core.gaits import gait_kernel_args
from hipwalk_control.core.kernel import kernel
from hipwalk_control.core.params import (ActuatorParams, Config, ConfigError, Gait, RobotParams,
                                         kernel_params, replace)
from hipwalk_sim.core.loop_kernel import CHANNELS, N_CHANNELS, RunParams, simulate
from hipwalk_sim.core.metrics import METRIC_NAMES, N_METRICS, MetricParams, metric_params
from hipwalk_sim.core.plant import PlantParams, new_plant

#: Plant parameters a run may set apart from the controller's (``plant_overrides``)
#: and the vectorised mode draws: name -> config section holding it.
DRAW_FIELDS = {
    "upper_mass_kg": "robot",
    "lower_mass_kg": "robot",
    "upper_inertia_kgm2": "robot",
    "lower_inertia_kgm2": "robot",
    "viscous_friction_nspm": "actuator",
    "coulomb_friction_n": "actuator",
    "supply_pressure_pa": "actuator",
}
DRAW_NAMES = tuple(DRAW_FIELDS)

#: The plant's knee stop, which a run may set apart from the controller's too
#: (``plant_overrides``: the three robot fields; ``knee_stop``: whether there is one)
#: and the vectorised mode may draw (:func:`hipwalk_sim.core.draws.draw_knee_stops`).
KNEE_STOP_FIELDS = {
    "knee_stop_angle_rad": "robot",
    "knee_stop_stiffness_nm_per_rad": "robot",
    "knee_stop_damping_nms_per_rad": "robot",
    "knee_stop_enabled": "sim",          # 1.0: a stop, 0.0: none
}


@kernel
def _run_single(state, hist, est_traj, est_force, noise, run, gait, plant, traj, force, sensors,
                metric, record, metrics) -> None:
    simulate(state, hist, est_traj, est_force, noise, run, gait, plant, traj, force, sensors,
             metric, record, metrics)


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
class Prepared:
    """A run's kernel arguments (:func:`prepare`), shared by the single and the vectorised mode."""

    state: np.ndarray
    hist: np.ndarray
    noise: np.ndarray
    gait: Gait
    run: RunParams
    gait_args: GaitArgs
    plant: PlantParams
    traj: TrajectoryParams
    force: ForceParams
    sensors: tuple
    metric: MetricParams
    options: dict


def _plant_params(cfg: Config, overrides: dict | None) -> tuple[RobotParams, ActuatorParams]:
    # The plant's true robot and actuator parameters: nominal, or with some
    # DRAW_FIELDS replaced (the controller keeps the nominal ones).
    if not overrides:
        return cfg.robot, cfg.actuator
    fields = {**DRAW_FIELDS, **{k: v for k, v in KNEE_STOP_FIELDS.items() if v == "robot"}}
    unknown = [name for name in overrides if name not in fields]
    if unknown:
        raise ValueError(f"plant_overrides: unknown parameter(s) {', '.join(unknown)}; "
                         f"expected some of {', '.join(fields)}")
    robot = {k: float(v) for k, v in overrides.items() if fields[k] == "robot"}
    act = {k: float(v) for k, v in overrides.items() if fields[k] == "actuator"}
    return replace(cfg.robot, **robot), replace(cfg.actuator, **act)


def prepare(cfg: Config, gait: Gait | str | None, duration_s: float, settle_s: float,
            knee_stop: bool | None, model_error: bool, ideal_sensors: bool,
            seed: int | None, initial_theta1_rad: float | None,
            plant_overrides: dict | None = None) -> Prepared:
    """Check a run's options and build its kernel arguments (see :func:`run_closed_loop`)."""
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
    traj = TrajectoryParams(kernel_params(gains), kernel_params(cfg.robot),
                            kernel_params(cfg.estimator), kernel_params(cfg.actuator),
                            float(cfg.limits.hip_torque_nm))
    options = dict(duration_s=n_periods * period_s, settle_s=settle_s,
                   knee_stop=bool(sim.knee_stop_enabled), model_error=bool(model_error),
                   ideal_sensors=bool(ideal_sensors), seed=seed, step_s=step_s,
                   period_s=period_s)
    return Prepared(state, hist, noise, gait, RunParams(n_periods, n_sub, period_s,
                                                        bool(ideal_sensors)),
                    gait_args(*gait_kernel_args(gait)),
                    PlantParams(kernel_params(plant_robot), kernel_params(plant_act),
                                kernel_params(sim)),
                    traj, force_params(cfg), kernel_params(cfg.sensors),
                    metric_params(settle_s, cfg.trajectory.boundary_layer_radps,
                                  cfg.force.boundary_layer_n,
                                  torque_limit_nm=cfg.limits.hip_torque_nm),
                    options)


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
        True plant values of some :data:`DRAW_FIELDS` parameters and of the knee
        stop's angle, stiffness and damping (:data:`KNEE_STOP_FIELDS`; SI units);
        the controller keeps the nominal ones.

    Returns
    -------
    SimResult
    """
    prep = prepare(cfg, gait, duration_s, settle_s, knee_stop, model_error, ideal_sensors,
                   seed, initial_theta1_rad, plant_overrides)
    record = np.zeros((prep.run.n_periods, N_CHANNELS))
    metrics = np.empty(N_METRICS)
    state = prep.state.copy()
    hist = prep.hist.copy()
    _run_single(state, hist, new_trajectory_state(), new_estimator_state(), prep.noise, prep.run,
                prep.gait_args, prep.plant, prep.traj, prep.force, prep.sensors, prep.metric,
                record, metrics)
    n_done = int(round(metrics[METRIC_NAMES.index("t_end_s")] / prep.run.period_s))
    series = {name: record[:n_done, i].copy() for i, name in enumerate(CHANNELS)}
    return SimResult(series=series, metrics=dict(zip(METRIC_NAMES, map(float, metrics))),
                     gait=prep.gait, options=prep.options)
