"""Vectorised closed loop: N plant parameter draws simulated at once.

:func:`draw_parameters` draws the plant parameters of
:data:`hipwalk_sim.core.closed_loop.DRAW_FIELDS` (masses, inertias, friction,
supply pressure); :func:`draw_knee_stops` draws the plant's knee stop
(:data:`hipwalk_sim.core.closed_loop.KNEE_STOP_FIELDS`: its angle off the calibrated one, its stiffness
and damping, or no stop at all), which :func:`run_draws` takes too (the
nominal stop where it is not given); :func:`run_draws` runs the closed loop of
:func:`hipwalk_sim.core.loop_kernel.simulate` once per draw (numba ``prange``
over draws, each a scalar closed loop), metric arrays out. The controller
keeps the nominal parameters (that is the robustness question); all draws
share the sensor-noise sequence (common random numbers), so N identical
draws reproduce the single run of
:func:`hipwalk_sim.core.closed_loop.run_closed_loop`.
"""
from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np

from hipwalk_control.core.cascade import TRAJECTORY_STATE_SIZE, ForceParams, GaitArgs, TrajectoryParams
from hipwalk_control.core.kernel import parallel_kernel, prange
from hipwalk_control.core.params import ActuatorParams, Config, Gait, RobotParams, SimParams
from hipwalk_sim.core.closed_loop import DRAW_FIELDS, DRAW_NAMES, KNEE_STOP_FIELDS, prepare
from hipwalk_sim.core.loop_kernel import N_CHANNELS, simulate
from hipwalk_sim.core.metrics import METRIC_NAMES, N_METRICS
from hipwalk_sim.core.plant import PlantParams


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
_I_STOP_ANGLE = _field_index(RobotParams, "knee_stop_angle_rad")
_I_STOP_K = _field_index(RobotParams, "knee_stop_stiffness_nm_per_rad")
_I_STOP_C = _field_index(RobotParams, "knee_stop_damping_nms_per_rad")
_I_STOP_ON = _field_index(SimParams, "knee_stop_enabled")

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


@parallel_kernel
def _run_many(draws, stops, state0, hist0, est_size, noise, run, metric, sensors, amplitude_rad,
              omega_radps, shape, robot, act, sim, traj_gains, traj_robot, traj_est, traj_act,
              torque_limit_nm, force_gains, force_est, force_act, force_limit_n, out) -> None:
    # The groups come apart (numba's parallel loop takes no tuple of tuples or
    # arrays) and are put together again per draw.
    for i in prange(draws.shape[0]):
        robot_i = _with_item(robot, _I_M1, draws[i, 0])
        robot_i = _with_item(robot_i, _I_M2, draws[i, 1])
        robot_i = _with_item(robot_i, _I_I1, draws[i, 2])
        robot_i = _with_item(robot_i, _I_I2, draws[i, 3])
        act_i = _with_item(act, _I_BETA, draws[i, 4])
        act_i = _with_item(act_i, _I_FC, draws[i, 5])
        act_i = _with_item(act_i, _I_PS, draws[i, 6])
        robot_i = _with_item(robot_i, _I_STOP_ANGLE, stops[i, 0])
        robot_i = _with_item(robot_i, _I_STOP_K, stops[i, 1])
        robot_i = _with_item(robot_i, _I_STOP_C, stops[i, 2])
        sim_i = _with_item(sim, _I_STOP_ON, stops[i, 3])
        state = state0.copy()
        hist = hist0.copy()
        est_traj = np.zeros(est_size)
        est_force = np.zeros(est_size)
        record = np.empty((0, N_CHANNELS))
        metrics = np.empty(N_METRICS)
        simulate(state, hist, est_traj, est_force, noise, run,
                 GaitArgs(amplitude_rad, omega_radps, shape), PlantParams(robot_i, act_i, sim_i),
                 TrajectoryParams(traj_gains, traj_robot, traj_est, traj_act, torque_limit_nm),
                 ForceParams(force_gains, force_est, force_act, force_limit_n), sensors, metric,
                 record, metrics)
        for j in range(N_METRICS):
            out[i, j] = metrics[j]


def _checked_count_and_spread(n: int, spread: float) -> int:
    """``n`` as an int >= 1 and ``spread`` in [0, 1), or ValueError."""
    n = int(n)
    if n < 1:
        raise ValueError(f"number of draws must be >= 1, got {n}")
    if not 0.0 <= spread < 1.0:
        raise ValueError(f"spread must be in [0, 1), got {spread!r}")
    return n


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
    n = _checked_count_and_spread(n, spread)
    rng = np.random.default_rng(cfg.sim.seed if seed is None else seed)
    out = {}
    for name, section in DRAW_FIELDS.items():
        nominal = getattr(getattr(cfg, section), name)
        out[name] = nominal * rng.uniform(1.0 - spread, 1.0 + spread, n)
    # Keep the supply above ambient (validity of the pneumatic model).
    floor = 1.05 * cfg.actuator.ambient_pressure_pa
    out["supply_pressure_pa"] = np.maximum(out["supply_pressure_pa"], floor)
    return out


#: :func:`draw_knee_stops`' defaults: the stop angle's error (rad), the relative spread of
#: stiffness and damping, the share of the draws without a stop.
KNEE_ANGLE_ERROR_RAD = 0.02
KNEE_STOP_SPREAD = 0.5
NO_STOP_SHARE = 0.2


def knee_stop_draws_text() -> str:
    """What :func:`draw_knee_stops` draws by default, in words (for tables and help)."""
    return (f"angle +-{KNEE_ANGLE_ERROR_RAD:g} rad, stiffness and damping "
            f"+-{100 * KNEE_STOP_SPREAD:g} %, none in {100 * NO_STOP_SHARE:g} % of the draws")


def draw_knee_stops(cfg: Config, n: int, angle_error_rad: float = KNEE_ANGLE_ERROR_RAD,
                    spread: float = KNEE_STOP_SPREAD, no_stop_share: float = NO_STOP_SHARE,
                    seed: int | None = None) -> dict[str, np.ndarray]:
    """N draws of the plant's knee stop around the calibrated one
    (:data:`hipwalk_sim.core.closed_loop.KNEE_STOP_FIELDS`).

    What a rig's stop is against what the controller was told: its angle
    off by U(-angle_error, +angle_error) (calibration, wear), its stiffness
    and damping nominal x U(1 - spread, 1 + spread), and in a share
    ``no_stop_share`` of the draws no stop at all.

    Parameters
    ----------
    cfg : Config
    n : int
        Number of draws (>= 1).
    angle_error_rad : float
        Half-width of the stop angle's error, rad (>= 0).
    spread : float
        Relative half-width of stiffness and damping, in [0, 1).
    no_stop_share : float
        Share of the draws without a stop, in [0, 1].
    seed : int, optional
        Seed (default ``sim.seed``); a stream of its own, so that the draws of
        :func:`draw_parameters` with the same seed do not change.

    Returns
    -------
    dict of str -> ndarray, shape (n,)
    """
    n = _checked_count_and_spread(n, spread)
    if not (math.isfinite(angle_error_rad) and angle_error_rad >= 0.0):
        raise ValueError(f"angle error must be >= 0 rad, got {angle_error_rad!r}")
    if not 0.0 <= no_stop_share <= 1.0:
        raise ValueError(f"share without a stop must be in [0, 1], got {no_stop_share!r}")
    rng = np.random.default_rng([cfg.sim.seed if seed is None else seed, _KNEE_STREAM])
    robot = cfg.robot
    return {
        "knee_stop_angle_rad": robot.knee_stop_angle_rad
        + rng.uniform(-angle_error_rad, angle_error_rad, n),
        "knee_stop_stiffness_nm_per_rad": robot.knee_stop_stiffness_nm_per_rad
        * rng.uniform(1.0 - spread, 1.0 + spread, n),
        "knee_stop_damping_nms_per_rad": robot.knee_stop_damping_nms_per_rad
        * rng.uniform(1.0 - spread, 1.0 + spread, n),
        "knee_stop_enabled": (rng.uniform(0.0, 1.0, n) >= no_stop_share).astype(float),
    }


def plant_draws(cfg: Config, n: int, spread: float = 0.2, seed: int | None = None,
                knee_stops: bool = False) -> dict[str, np.ndarray]:
    """:func:`draw_parameters`, and with ``knee_stops`` :func:`draw_knee_stops` (its
    defaults) on the same seed: the draws of the study, ``offline_sim --draws`` and ``tune``."""
    draws = draw_parameters(cfg, n, spread, seed)
    if knee_stops:
        draws.update(draw_knee_stops(cfg, n, seed=seed))
    return draws


#: The knee-stop draws' own random stream (beside the seed).
_KNEE_STREAM = 0x4B4E4545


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
        SI units; see :func:`draw_parameters`), and optionally per
        :data:`~hipwalk_sim.core.closed_loop.KNEE_STOP_FIELDS` name (:func:`draw_knee_stops`; a field not
        given is the nominal stop, ``knee_stop`` deciding whether there is one).
    gait, duration_s, settle_s, knee_stop, model_error, ideal_sensors, seed
        As :func:`hipwalk_sim.core.closed_loop.run_closed_loop`.

    Returns
    -------
    dict of str -> ndarray, shape (N,)
        One array per :data:`METRIC_NAMES` entry.
    """
    missing = [name for name in DRAW_NAMES if name not in draws]
    unknown = [name for name in draws if name not in DRAW_FIELDS and name not in KNEE_STOP_FIELDS]
    if missing or unknown:
        raise ValueError(f"draws: missing {missing}, unknown {unknown}")
    columns = [np.asarray(draws[name], dtype=float).ravel() for name in DRAW_NAMES]
    n = columns[0].size
    if n < 1 or any(c.size != n for c in columns):
        raise ValueError("draws: all arrays must have the same length >= 1")
    values = np.ascontiguousarray(np.column_stack(columns))
    if not np.all(np.isfinite(values)) or np.any(values[:, :4] <= 0.0) \
            or np.any(values[:, 4:6] < 0.0) \
            or np.any(values[:, 6] <= cfg.actuator.ambient_pressure_pa):
        raise ValueError("draws: masses and inertias must be > 0, friction >= 0, "
                         "supply above ambient")
    prep = prepare(cfg, gait, duration_s, settle_s, knee_stop, model_error, ideal_sensors,
                   seed, None)
    stops = _knee_stop_columns(draws, n, prep.plant)
    out = np.empty((n, N_METRICS))
    # Hand the draws out one at a time (dynamic scheduling): draws differ in
    # cost and the cores may be shared, so equal static chunks leave a thread idle.
    with numba.parallel_chunksize(1):
        # Every estimator gets the trajectory controller's (longer) state size.
        _run_many(values, stops, prep.state, prep.hist, TRAJECTORY_STATE_SIZE, prep.noise, prep.run,
                  prep.metric, prep.sensors, *prep.gait_args, *prep.plant, *prep.traj,
                  *prep.force, out)
    return {name: out[:, i].copy() for i, name in enumerate(METRIC_NAMES)}


def _knee_stop_columns(draws: dict, n: int, plant: PlantParams) -> np.ndarray:
    """The (n, 4) knee-stop array of :func:`_run_many`: the draws' values, else the plant's."""
    nominal = {"knee_stop_angle_rad": plant.robot[_I_STOP_ANGLE],
               "knee_stop_stiffness_nm_per_rad": plant.robot[_I_STOP_K],
               "knee_stop_damping_nms_per_rad": plant.robot[_I_STOP_C],
               "knee_stop_enabled": plant.sim[_I_STOP_ON]}
    columns = []
    for name in KNEE_STOP_FIELDS:
        column = (np.asarray(draws[name], dtype=float).ravel() if name in draws
                  else np.full(n, float(nominal[name])))
        if column.size != n or not np.all(np.isfinite(column)):
            raise ValueError(f"draws: {name} must hold {n} finite values")
        columns.append(column)
    stops = np.ascontiguousarray(np.column_stack(columns))
    if np.any(stops[:, 1] <= 0.0) or np.any(stops[:, 2] < 0.0) \
            or not np.all(np.isin(stops[:, 3], (0.0, 1.0))):
        raise ValueError("draws: knee stop stiffness must be > 0, damping >= 0, "
                         "knee_stop_enabled 0 or 1")
    return stops
