"""Frozen parameter dataclasses and the reading of ROS 2 parameter files.

The YAML files under ``src/hipwalk_bringup/config`` are the single source of
truth for every constant. They are written as ROS 2 parameter files
(``/**: ros__parameters: <section>: {...}``) so that the nodes load them
with ``--ros-args --params-file`` and the ROS-free core loads the very same
files (:func:`hipwalk_control.core.config.load_config`). Field names here
equal the YAML keys, so a section maps onto its dataclass one to one; an
unknown or missing key is an error, never a silent default.

Each value's type, unit and range are declared in
``parameters.schema.yaml`` beside the values and checked from there
(:mod:`hipwalk_control.core.param_schema`) before a dataclass is built; the
dataclasses check only the relations between fields (``rod_m < bore_m``).

Nothing in this module imports ROS.
"""
from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import yaml

GAIT_NAMES = ("stroll", "average", "brisk", "custom", "passive")
LEG_MODELS = ("physical", "paper")
#: Trajectory controllers: the paper's SMC (eqs 19-28) and the knee-stop-aware
#: hybrid of hipwalk_control.core.hybrid_smc.
CONTROLLERS = ("paper", "hybrid")
#: What the sim and the driver do with a leg's valve commands while a publisher
#: other than its force controller writes them (hipwalk_control.core.safety.unexpected_writers):
#: report it (WARN on /diagnostics, commands applied) or refuse every command (valve safe).
FOREIGN_VALVE_COMMANDS = ("report", "refuse")


class ConfigError(ValueError):
    """A parameter value or a configuration file is invalid (one-line reason)."""


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


def _mapping(value: Any, section: str) -> Mapping[str, Any]:
    _require(isinstance(value, Mapping), f"section {section!r}: expected a mapping of keys, "
                                         f"got {value!r}")
    return value


@dataclass(frozen=True)
class RobotParams:
    """Two-link leg (Table 1) and its knee stop. Lengths m, masses kg, inertias kg m^2."""

    gravity_mps2: float
    upper_length_m: float
    upper_mass_kg: float
    upper_com_m: float
    upper_inertia_kgm2: float
    lower_length_m: float
    lower_mass_kg: float
    lower_com_m: float
    lower_inertia_kgm2: float
    knee_stop_angle_rad: float
    knee_stop_stiffness_nm_per_rad: float
    knee_stop_damping_nms_per_rad: float



@dataclass(frozen=True)
class ActuatorParams:
    """Cylinder, lever geometry (Fig 7), air, tubes and valve. SI units, absolute pressures."""

    lever_length_m: float
    leg_attach_m: float
    lever_angle_rad: float
    cylinder_retracted_m: float
    stroke_m: float
    bore_m: float
    rod_m: float
    dead_volume_1_m3: float
    dead_volume_2_m3: float
    viscous_friction_nspm: float
    coulomb_friction_n: float
    supply_pressure_pa: float
    ambient_pressure_pa: float
    temperature_k: float
    gas_constant_jpkgk: float
    heat_ratio: float
    alpha_in: float
    alpha_out: float
    alpha_work: float
    discharge_coefficient: float
    critical_pressure_ratio: float
    air_viscosity_pas: float
    tube_length_m: float
    tube_inner_diameter_m: float
    valve_max_area_m2: float
    spool_max_m: float
    spool_overlap_m: float
    valve_current_center_a: float
    valve_current_span_a: float
    spool_natural_freq_hz: float
    spool_damping_ratio: float

    def __post_init__(self) -> None:
        _require(self.rod_m < self.bore_m, "ActuatorParams.rod_m must be smaller than bore_m")
        _require(self.supply_pressure_pa > self.ambient_pressure_pa,
                 "ActuatorParams.supply_pressure_pa must exceed ambient_pressure_pa")
        _require(self.spool_overlap_m < self.spool_max_m,
                 "ActuatorParams.spool_overlap_m must be smaller than spool_max_m")

    @property
    def piston_area_m2(self) -> float:
        """A1, the full bore area (m^2)."""
        return math.pi * self.bore_m ** 2 / 4.0

    @property
    def rod_area_m2(self) -> float:
        """Ar, the rod cross-section (m^2)."""
        return math.pi * self.rod_m ** 2 / 4.0

    @property
    def annulus_area_m2(self) -> float:
        """A2 = A1 - Ar, the rod-side area (m^2)."""
        return self.piston_area_m2 - self.rod_area_m2


@dataclass(frozen=True)
class TrajectoryGains:
    """Trajectory SMC (eqs 19-28). lambda 1/s, Phi rad/s, eta N m.

    ``controller`` selects the law (``paper`` | ``hybrid``); the ``knee_*`` and
    ``impact_*`` fields are the hybrid controller's (hipwalk_control.core.hybrid_smc).
    """

    lambda_per_s: float
    boundary_layer_radps: float
    eta_nm: float
    model_error_fraction: float
    mass_factor: float
    coriolis_factor: float
    gravity_factor: float
    leg_model: str
    controller: str
    knee_lock_enter_rad: float
    knee_lock_exit_rad: float
    knee_lock_rate_radps: float
    knee_limit_rise_radps: float
    knee_limit_decay_radps: float
    knee_stop_absent_rad: float
    knee_arrive_radps: float
    knee_rest_radps: float
    knee_rest_s: float
    impact_horizon_s: float
    locked_lambda_per_s: float
    reach_rate_per_s: float
    integral_gain_per_s2: float

    def __post_init__(self) -> None:
        _require(self.knee_lock_exit_rad > self.knee_lock_enter_rad,
                 "TrajectoryGains.knee_lock_exit_rad must exceed knee_lock_enter_rad (hysteresis)")


@dataclass(frozen=True)
class ForceGains:
    """Force SMC (eqs 30-38). Kv N/s, Phi N."""

    kv_npers: float
    boundary_layer_n: float


@dataclass(frozen=True)
class LimitParams:
    """Saturation limits of the commands (N m, N)."""

    hip_torque_nm: float
    force_n: float


@dataclass(frozen=True)
class ControlParams:
    """Control loop timing; sensor loss after ``sensor_timeout_s`` without a fresh sample.

    ``realtime_priority``: SCHED_FIFO priority (1..99, 0: the normal
    scheduler) bringup gives the sim or driver and the controllers of a run
    on the wall clock (:func:`hipwalk_control.ros.realtime.set_realtime_priority`).
    ``foreign_valve_commands``: one of :data:`FOREIGN_VALVE_COMMANDS`, what
    the sim and the driver do while an unexpected publisher writes a leg's
    valve command.
    """

    rate_hz: float
    sensor_timeout_s: float
    realtime_priority: int
    foreign_valve_commands: str

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class Gait:
    """theta1d(t) = -amplitude_rad * sin(omega_radps * t), or a periodic shape.

    With ``fourier`` = (a0, a1, b1, a2, b2, ...) (computed, never in the YAML:
    the passive gait) theta1d(t) = amplitude_rad * (a0 + sum_k a_k cos(k w t)
    + b_k sin(k w t)), w = omega_radps (hipwalk_control.core.gaits.shaped_reference).
    """

    name: str
    amplitude_rad: float
    omega_radps: float
    fourier: tuple = field(default=(), metadata={"derived": True})

    def __post_init__(self) -> None:
        _require(self.name in GAIT_NAMES,
                 f"unknown gait {self.name!r}, expected one of {', '.join(GAIT_NAMES)}")
        # Gaits are also built in code (custom, passive), not only from the checked YAML:
        # the kernels need a positive frequency whatever the source.
        _require(isinstance(self.amplitude_rad, (int, float)) and math.isfinite(self.amplitude_rad)
                 and self.amplitude_rad >= 0.0,
                 f"Gait.amplitude_rad must be >= 0, got {self.amplitude_rad!r}")
        _require(isinstance(self.omega_radps, (int, float)) and math.isfinite(self.omega_radps)
                 and self.omega_radps > 0.0, f"Gait.omega_radps must be > 0, got {self.omega_radps!r}")
        _require(len(self.fourier) == 0 or len(self.fourier) % 2 == 1,
                 "Gait.fourier must hold a0 and (a_k, b_k) pairs")
        _require(all(math.isfinite(c) for c in self.fourier), "Gait.fourier must be finite")


@dataclass(frozen=True)
class PassiveGaitParams:
    """Compass-gait limit cycle of the ``passive`` gait (hipwalk_control.core.passive_gait).

    Slope rad, hip point mass kg, number of Fourier harmonics of the reference.
    """

    slope_rad: float
    hip_mass_kg: float
    harmonics: int


#: The longest gait ramp (gait.ramp_s), s: a stop ramps down over it too, and must end soon.
MAX_RAMP_S = 30.0


@dataclass(frozen=True)
class GaitTable:
    """The named gaits of gaits.yaml and the selected one.

    ``passive`` (the compass-gait parameters of gaits.passive) and ``robot``
    (the legs it is computed for) make the ``passive`` gait; it is computed on
    first use by ``passive_solver`` (robot, passive) -> Gait, which the loader
    hands in (:func:`hipwalk_control.core.config.load_config` passes
    :func:`hipwalk_control.core.passive_gait.passive_gait`): this module knows
    nothing of the gait solver.
    """

    name: str
    custom_amplitude_rad: float
    custom_omega_radps: float
    ramp_s: float = 0.0  # the gait's amplitude ramps up over this long at the start (0: none)
    named: Mapping[str, Gait] = field(default_factory=dict)
    passive: PassiveGaitParams | None = None
    robot: RobotParams | None = None
    passive_solver: Callable[[RobotParams, PassiveGaitParams], Gait] | None = field(
        default=None, compare=False, repr=False, metadata={"derived": True})

    def get(self, name: str | None = None) -> Gait:
        """The gait ``name`` (default: the selected one)."""
        name = self.name if name is None else name
        if name == "custom":
            return Gait("custom", self.custom_amplitude_rad, self.custom_omega_radps)
        if name == "passive":
            _require(self.passive is not None and self.robot is not None,
                     "gait 'passive' needs the section gaits.passive (gaits.yaml)")
            _require(self.passive_solver is not None,
                     "gait 'passive' needs its solver (load the configuration with "
                     "hipwalk_control.core.config.load_config)")
            return self.passive_solver(self.robot, self.passive)
        if name not in self.named:
            raise ConfigError(f"unknown gait {name!r}, expected one of {', '.join(GAIT_NAMES)}")
        return self.named[name]


@dataclass(frozen=True)
class SimParams:
    """Plant integration (step s), noise seed, knee stop switch, friction smoothing (m/s),
    restitution of the piston on the cylinder's end caps (0: stops dead, 1: elastic)."""

    step_s: float
    seed: int
    knee_stop_enabled: bool
    coulomb_smoothing_mps: float
    end_cap_restitution: float


@dataclass(frozen=True)
class SensorParams:
    """ADC and sensor ranges/noise (SI units, 1-sigma noise)."""

    adc_bits: int
    pressure_min_pa: float
    pressure_max_pa: float
    pressure_noise_pa: float
    position_range_m: float
    position_noise_m: float
    knee_range_rad: float
    knee_noise_rad: float

    def __post_init__(self) -> None:
        _require(self.pressure_max_pa > self.pressure_min_pa,
                 "SensorParams.pressure_max_pa must exceed pressure_min_pa")


@dataclass(frozen=True)
class EstimatorParams:
    """Cut-off frequencies (Hz) of the state estimator's filters."""

    velocity_cutoff_hz: float
    acceleration_cutoff_hz: float


@dataclass(frozen=True)
class Config:
    """Everything under hipwalk_bringup/config, as frozen dataclasses."""

    robot: RobotParams
    actuator: ActuatorParams
    trajectory: TrajectoryGains
    force: ForceGains
    control: ControlParams
    limits: LimitParams
    gaits: GaitTable
    sim: SimParams
    sensors: SensorParams
    estimator: EstimatorParams

    @property
    def gait(self) -> Gait:
        """The selected gait."""
        return self.gaits.get()


# Which dataclass each flat YAML section builds (the gait sections are special).
SECTIONS: dict[str, type] = {
    "robot": RobotParams,
    "actuator": ActuatorParams,
    "trajectory": TrajectoryGains,
    "force": ForceGains,
    "control": ControlParams,
    "limits": LimitParams,
    "sim": SimParams,
    "sensors": SensorParams,
    "estimator": EstimatorParams,
}

CONFIG_FILES = ("robot.yaml", "actuator.yaml", "gains.yaml", "gaits.yaml", "sim.yaml")
#: The Arduino driver's file (hipwalk_driver.core.calibration); the sim reads its watchdog too.
DRIVER_FILE = "driver.yaml"
#: The search space and objective of gain tuning (hipwalk_sim.core.tuning.load_space): the
#: one YAML file of the folder that is not a parameters file.
TUNE_SPACE_FILE = "tune.yaml"


def build_section(cls: type, values: Mapping[str, Any], section: str,
                  check: Callable[[Mapping[str, Any]], None] | None = None) -> Any:
    """Build dataclass ``cls`` from ``values``; unknown or missing keys raise ConfigError.

    ``check`` (e.g. the schema's, :func:`hipwalk_control.core.param_schema.check_values`)
    sees the values once their keys are known good, before the dataclass is built.
    """
    _mapping(values, section)
    # Derived fields (Gait.fourier) are computed, never YAML keys.
    names = {f.name for f in fields(cls)
             if f.init and f.name != "named" and not f.metadata.get("derived")}
    unknown = set(values) - names
    missing = names - set(values)
    _require(not unknown, f"section {section!r}: unknown key(s) {', '.join(sorted(unknown))}")
    _require(not missing, f"section {section!r}: missing key(s) {', '.join(sorted(missing))}")
    if check is not None:
        check(values)
    kwargs = {}
    for f in fields(cls):
        if f.name not in values:
            continue
        value = values[f.name]
        # YAML writes 2 for 2.0; the dataclasses hold floats where declared float.
        if f.type in ("float", float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        kwargs[f.name] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:  # wrong value type reaching a comparison
        raise ConfigError(f"section {section!r}: {exc}") from exc


def _ros_parameters(document: Any, path: Path) -> Mapping[str, Any]:
    _require(isinstance(document, dict), f"{path}: not a YAML mapping")
    merged: dict[str, Any] = {}
    for node_name, body in document.items():
        _require(isinstance(body, dict) and "ros__parameters" in body,
                 f"{path}: node entry {node_name!r} has no ros__parameters")
        _require(isinstance(body["ros__parameters"], dict),
                 f"{path}: the ros__parameters of {node_name!r} are not a mapping")
        merged.update(body["ros__parameters"])
    return merged


def read_yaml(path: str | Path) -> Any:
    """The YAML document of the file ``path``.

    Raises
    ------
    ConfigError
        One line: the file is not UTF-8 text, is not valid YAML (where and
        why), or cannot be read (FileNotFoundError is raised as it is).
    """
    try:
        with open(path, encoding="utf-8") as stream:
            return yaml.safe_load(stream)
    except FileNotFoundError:
        raise
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML{where}: {problem}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read it ({exc.strerror or exc})") from None


def load_sections(paths: list[Path]) -> dict[str, Any]:
    """Merge the ``ros__parameters`` of several parameter files into one dict of sections."""
    sections: dict[str, Any] = {}
    for path in paths:
        document = read_yaml(path)
        for key, value in _ros_parameters(document, path).items():
            if isinstance(value, dict) and isinstance(sections.get(key), dict):
                sections[key] = {**sections[key], **value}
            else:
                sections[key] = value
    return sections


def apply_override(sections: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``sections[a][b]... = value`` for a dotted key ``a.b...`` that must exist."""
    keys = dotted.split(".")
    node = sections
    for key in keys[:-1]:
        _require(isinstance(node, dict) and key in node, f"unknown parameter {dotted!r}")
        node = node[key]
    _require(isinstance(node, dict) and keys[-1] in node, f"unknown parameter {dotted!r}")
    node[keys[-1]] = value


def replace(obj: Any, **changes: Any) -> Any:
    """``dataclasses.replace``: frozen dataclasses stay frozen, relations between fields are checked.

    The schema's per-value checks are the loader's
    (:func:`hipwalk_control.core.config.load_config`): pass a changed value
    through ``overrides`` there to have it checked.
    """
    return dataclasses.replace(obj, **changes)


def flatten(config: Config) -> dict[str, Any]:
    """Dotted ``section.key`` -> value of every parameter (for ROS parameter declaration)."""
    flat: dict[str, Any] = {}
    for name in SECTIONS:
        section = getattr(config, name)
        for f in fields(section):
            flat[f"{name}.{f.name}"] = getattr(section, f.name)
    flat["gait.name"] = config.gaits.name
    flat["gait.custom_amplitude_rad"] = config.gaits.custom_amplitude_rad
    flat["gait.custom_omega_radps"] = config.gaits.custom_omega_radps
    for gait_name, gait in config.gaits.named.items():
        flat[f"gaits.{gait_name}.amplitude_rad"] = gait.amplitude_rad
        flat[f"gaits.{gait_name}.omega_radps"] = gait.omega_radps
    if config.gaits.passive is not None:
        for f in fields(config.gaits.passive):
            flat[f"gaits.passive.{f.name}"] = getattr(config.gaits.passive, f.name)
    return flat


# --- Kernel views -----------------------------------------------------------
# The numeric kernels are compiled with numba (see hipwalk_control.core.kernel), and
# numba cannot read a dataclass. Each parameter dataclass therefore has a flat
# NamedTuple view with the same field names (floats only, strings encoded as
# integers, derived areas added), built once from the dataclass: the values
# still have one source.

LEG_MODEL_IDS = {name: index for index, name in enumerate(LEG_MODELS)}
CONTROLLER_IDS = {name: index for index, name in enumerate(CONTROLLERS)}
#: String fields encoded as integers in the kernel views: field -> (kernel name, ids).
_ENCODED = {"leg_model": ("leg_model_id", LEG_MODEL_IDS),
            "controller": ("controller_id", CONTROLLER_IDS)}
_KERNEL_EXTRAS = {
    ActuatorParams: ("piston_area_m2", "rod_area_m2", "annulus_area_m2"),
    ControlParams: ("period_s",),
}
_KERNEL_TYPES: dict[type, type] = {}


def _kernel_fields(cls: type) -> list[tuple[str, str, Any]]:
    """(kernel name, field name, id table or None) of the fields a kernel sees, in order."""
    out = []
    for f in fields(cls):
        if f.name in _ENCODED:
            kernel_name, ids = _ENCODED[f.name]
            out.append((kernel_name, f.name, ids))
        elif f.type in ("str", str) or f.name == "named" or f.metadata.get("derived"):
            continue
        else:
            out.append((f.name, f.name, None))
    return out


def _kernel_type(cls: type) -> type:
    """The NamedTuple type of ``cls``'s kernel view (made once, from the field declarations)."""
    if cls not in _KERNEL_TYPES:
        names = [name for name, _, _ in _kernel_fields(cls)] + list(_KERNEL_EXTRAS.get(cls, ()))
        kernel_type = collections.namedtuple(cls.__name__ + "K", names)
        # Importable as hipwalk_control.core.params.<Name>K (see __getattr__): numba's
        # on-disk cache pickles argument types, and a class that cannot be found by
        # name is pickled by value, so every process would see a "new" type, miss the
        # cache and recompile every kernel.
        globals()[kernel_type.__name__] = kernel_type
        _KERNEL_TYPES[cls] = kernel_type
    return _KERNEL_TYPES[cls]


def kernel_params(obj: Any) -> tuple:
    """Flat NamedTuple of a parameter dataclass, for the compiled kernels.

    Float fields keep their names; ``leg_model`` becomes ``leg_model_id``
    (index into :data:`LEG_MODELS`) and ``controller`` ``controller_id``
    (index into :data:`CONTROLLERS`); string fields, ``Gait.name`` and derived
    fields (``Gait.fourier``) are dropped; booleans become 0.0/1.0; properties
    listed for the class are added.
    """
    cls = type(obj)
    values = [ids[getattr(obj, name)] if ids is not None else float(getattr(obj, name))
              for _, name, ids in _kernel_fields(cls)]
    values += [float(getattr(obj, extra)) for extra in _KERNEL_EXTRAS.get(cls, ())]
    return _kernel_type(cls)(*values)


def __getattr__(name: str) -> type:
    # A cached kernel loaded before this process made its argument type: numba
    # unpickles ``<Name>K`` by name, so it is made here from the dataclass.
    cls = globals().get(name[:-1]) if name.endswith("K") else None
    if isinstance(cls, type) and is_dataclass(cls):
        return _kernel_type(cls)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
