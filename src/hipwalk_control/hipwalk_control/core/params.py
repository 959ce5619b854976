"""Frozen parameter dataclasses and their YAML loader.

The YAML files under ``hipwalk_bringup/config`` are the single source of
truth for every constant. They are written as ROS 2 parameter files
(``/**: ros__parameters: <section>: {...}``) so that the nodes load them
with ``--ros-args --params-file`` and the ROS-free core loads the very same
files with :func:`load_config`. Field names here equal the YAML keys, so a
section maps onto its dataclass one to one; an unknown or missing key is an
error, never a silent default.

Nothing in this module imports ROS.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
import os
import re
import sys
from dataclasses import dataclass, field, fields
from fractions import Fraction
from pathlib import Path
from typing import Any, Mapping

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


#: Section -> fields the dataclasses require to be >= 0 (filled as they validate;
#: the ROS layer turns it into parameter ranges, so the rule is written once).
NON_NEGATIVE_FIELDS: dict[str, set[str]] = {}


def _record_non_negative(obj: Any, names: tuple[str, ...]) -> None:
    section = _SECTION_OF.get(type(obj).__name__)
    if section is not None:
        NON_NEGATIVE_FIELDS.setdefault(section, set()).update(names)


def _positive(obj: Any, *names: str) -> None:
    _record_non_negative(obj, names)
    for name in names:
        value = getattr(obj, name)
        # A number first: math.isfinite('abc') would raise a TypeError without the field's name.
        _require(isinstance(value, numbers.Real) and math.isfinite(value) and value > 0.0,
                 f"{type(obj).__name__}.{name} must be > 0, got {value!r}")


def _non_negative(obj: Any, *names: str) -> None:
    _record_non_negative(obj, names)
    for name in names:
        value = getattr(obj, name)
        _require(isinstance(value, numbers.Real) and math.isfinite(value) and value >= 0.0,
                 f"{type(obj).__name__}.{name} must be >= 0, got {value!r}")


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

    def __post_init__(self) -> None:
        _positive(self, "gravity_mps2", "upper_length_m", "upper_mass_kg", "upper_com_m",
                  "upper_inertia_kgm2", "lower_length_m", "lower_mass_kg", "lower_com_m",
                  "lower_inertia_kgm2")
        _non_negative(self, "knee_stop_stiffness_nm_per_rad", "knee_stop_damping_nms_per_rad")
        _require(math.isfinite(self.knee_stop_angle_rad), "RobotParams.knee_stop_angle_rad must be finite")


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
        _positive(self, "lever_length_m", "leg_attach_m", "cylinder_retracted_m", "stroke_m",
                  "bore_m", "rod_m", "dead_volume_1_m3", "dead_volume_2_m3",
                  "supply_pressure_pa", "ambient_pressure_pa", "temperature_k",
                  "gas_constant_jpkgk", "heat_ratio", "alpha_in", "alpha_out", "alpha_work",
                  "discharge_coefficient", "critical_pressure_ratio", "air_viscosity_pas",
                  "tube_inner_diameter_m", "valve_max_area_m2", "spool_max_m",
                  "valve_current_span_a", "spool_natural_freq_hz", "spool_damping_ratio")
        _non_negative(self, "viscous_friction_nspm", "coulomb_friction_n", "tube_length_m",
                      "spool_overlap_m", "valve_current_center_a")
        _require(math.isfinite(self.lever_angle_rad), "ActuatorParams.lever_angle_rad must be finite")
        _require(self.rod_m < self.bore_m, "ActuatorParams.rod_m must be smaller than bore_m")
        _require(self.supply_pressure_pa > self.ambient_pressure_pa,
                 "ActuatorParams.supply_pressure_pa must exceed ambient_pressure_pa")
        _require(self.critical_pressure_ratio < 1.0,
                 "ActuatorParams.critical_pressure_ratio must be < 1")
        _require(self.heat_ratio > 1.0, "ActuatorParams.heat_ratio must be > 1")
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
    impact_horizon_s: float
    reach_rate_per_s: float

    def __post_init__(self) -> None:
        _require(self.leg_model in LEG_MODELS,
                 f"unknown leg model {self.leg_model!r}, expected one of {', '.join(LEG_MODELS)}")
        _require(self.controller in CONTROLLERS,
                 f"unknown trajectory controller {self.controller!r}, expected one of "
                 f"{', '.join(CONTROLLERS)}")
        _positive(self, "lambda_per_s", "boundary_layer_radps", "eta_nm", "knee_lock_exit_rad")
        _non_negative(self, "model_error_fraction", "mass_factor", "coriolis_factor",
                      "gravity_factor", "knee_lock_enter_rad", "knee_lock_rate_radps",
                      "impact_horizon_s", "reach_rate_per_s")
        _require(self.mass_factor > 0.0, "TrajectoryGains.mass_factor must be > 0")
        _require(self.knee_lock_exit_rad > self.knee_lock_enter_rad,
                 "TrajectoryGains.knee_lock_exit_rad must exceed knee_lock_enter_rad (hysteresis)")


@dataclass(frozen=True)
class ForceGains:
    """Force SMC (eqs 30-38). Kv N/s, Phi N."""

    kv_npers: float
    boundary_layer_n: float

    def __post_init__(self) -> None:
        _positive(self, "kv_npers", "boundary_layer_n")


@dataclass(frozen=True)
class LimitParams:
    """Saturation limits of the commands (N m, N)."""

    hip_torque_nm: float
    force_n: float

    def __post_init__(self) -> None:
        _positive(self, "hip_torque_nm", "force_n")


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

    def __post_init__(self) -> None:
        _positive(self, "rate_hz", "sensor_timeout_s")
        _require(isinstance(self.realtime_priority, int)
                 and not isinstance(self.realtime_priority, bool)
                 and 0 <= self.realtime_priority <= 99,
                 f"ControlParams.realtime_priority must be an integer in 0..99, got "
                 f"{self.realtime_priority!r}")
        _require(self.foreign_valve_commands in FOREIGN_VALVE_COMMANDS,
                 f"ControlParams.foreign_valve_commands must be one of "
                 f"{', '.join(FOREIGN_VALVE_COMMANDS)}, got {self.foreign_valve_commands!r}")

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
        _non_negative(self, "amplitude_rad")
        _positive(self, "omega_radps")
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

    def __post_init__(self) -> None:
        _require(math.isfinite(self.slope_rad) and 0.0 < self.slope_rad < 0.3,
                 f"PassiveGaitParams.slope_rad must be in (0, 0.3) rad, got {self.slope_rad!r}")
        _require(math.isfinite(self.hip_mass_kg) and self.hip_mass_kg >= 0.0,
                 f"PassiveGaitParams.hip_mass_kg must be >= 0, got {self.hip_mass_kg!r}")
        _require(isinstance(self.harmonics, int) and not isinstance(self.harmonics, bool)
                 and 1 <= self.harmonics <= 40,
                 f"PassiveGaitParams.harmonics must be an integer in 1..40, got {self.harmonics!r}")


#: The longest gait ramp (gait.ramp_s), s: a stop ramps down over it too, and must end soon.
MAX_RAMP_S = 30.0


@dataclass(frozen=True)
class GaitTable:
    """The named gaits of gaits.yaml and the selected one.

    ``passive`` (the compass-gait parameters of gaits.passive) and ``robot``
    (the legs it is computed for) make the ``passive`` gait; it is computed on
    first use (hipwalk_control.core.passive_gait, cached).
    """

    name: str
    custom_amplitude_rad: float
    custom_omega_radps: float
    ramp_s: float = 0.0  # the gait's amplitude ramps up over this long at the start (0: none)
    named: Mapping[str, Gait] = field(default_factory=dict)
    passive: PassiveGaitParams | None = None
    robot: RobotParams | None = None

    def __post_init__(self) -> None:
        _require(self.name in GAIT_NAMES,
                 f"unknown gait {self.name!r}, expected one of {', '.join(GAIT_NAMES)}")
        _non_negative(self, "ramp_s")
        _require(self.ramp_s <= MAX_RAMP_S,
                 f"GaitTable.ramp_s must be at most {MAX_RAMP_S:g} s, got {self.ramp_s!r}")

    def get(self, name: str | None = None) -> Gait:
        """The gait ``name`` (default: the selected one)."""
        name = self.name if name is None else name
        if name == "custom":
            return Gait("custom", self.custom_amplitude_rad, self.custom_omega_radps)
        if name == "passive":
            _require(self.passive is not None and self.robot is not None,
                     "gait 'passive' needs the section gaits.passive (gaits.yaml)")
            # Imported here: scipy is only needed when the passive gait is used.
            from hipwalk_control.core.passive_gait import passive_gait
            return passive_gait(self.robot, self.passive)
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

    def __post_init__(self) -> None:
        _positive(self, "step_s", "coulomb_smoothing_mps")
        _non_negative(self, "end_cap_restitution")
        _require(self.end_cap_restitution <= 1.0,
                 f"SimParams.end_cap_restitution must be in [0, 1], got {self.end_cap_restitution!r}")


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
        _require(isinstance(self.adc_bits, int) and 1 <= self.adc_bits <= 24,
                 f"SensorParams.adc_bits must be an integer in 1..24, got {self.adc_bits!r}")
        _require(self.pressure_max_pa > self.pressure_min_pa,
                 "SensorParams.pressure_max_pa must exceed pressure_min_pa")
        _positive(self, "position_range_m", "knee_range_rad")
        _non_negative(self, "pressure_noise_pa", "position_noise_m", "knee_noise_rad")


@dataclass(frozen=True)
class EstimatorParams:
    """Cut-off frequencies (Hz) of the state estimator's filters."""

    velocity_cutoff_hz: float
    acceleration_cutoff_hz: float

    def __post_init__(self) -> None:
        _positive(self, "velocity_cutoff_hz", "acceleration_cutoff_hz")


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

_SECTION_OF = {cls.__name__: name for name, cls in SECTIONS.items()}

CONFIG_FILES = ("robot.yaml", "actuator.yaml", "gains.yaml", "gaits.yaml", "sim.yaml")
#: The Arduino driver's file (hipwalk_driver.core.calibration); the sim reads its watchdog too.
DRIVER_FILE = "driver.yaml"


def build_section(cls: type, values: Mapping[str, Any], section: str) -> Any:
    """Build dataclass ``cls`` from ``values``; unknown or missing keys raise ConfigError."""
    _mapping(values, section)
    # Derived fields (Gait.fourier) are computed, never YAML keys.
    names = {f.name for f in fields(cls)
             if f.init and f.name != "named" and not f.metadata.get("derived")}
    unknown = set(values) - names
    missing = names - set(values)
    _require(not unknown, f"section {section!r}: unknown key(s) {', '.join(sorted(unknown))}")
    _require(not missing, f"section {section!r}: missing key(s) {', '.join(sorted(missing))}")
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


def config_from_sections(sections: Mapping[str, Any]) -> Config:
    """Build a :class:`Config` from a dict of sections (as in the YAML files)."""
    built = {}
    for name, cls in SECTIONS.items():
        _require(name in sections, f"missing configuration section {name!r}")
        built[name] = build_section(cls, sections[name], name)
    _require("gait" in sections and "gaits" in sections, "missing section 'gait' or 'gaits'")
    for name in ("gait", "gaits"):
        _mapping(sections[name], name)
    named = {
        gait_name: build_section(Gait, {"name": gait_name, **_mapping(body, f"gaits.{gait_name}")},
                                 f"gaits.{gait_name}")
        for gait_name, body in sections["gaits"].items() if gait_name != "passive"
    }
    passive = None
    if "passive" in sections["gaits"]:
        passive = build_section(PassiveGaitParams, sections["gaits"]["passive"], "gaits.passive")
    built["gaits"] = GaitTable(named=named, passive=passive, robot=built["robot"], **{
        k: (float(v) if isinstance(v, int) else v) for k, v in sections["gait"].items()
    })
    if built["gaits"].name == "passive":
        built["gaits"].get()  # computes (or loads) the limit cycle; ConfigError if there is none
    return Config(**built)


def default_config_dir() -> Path:
    """Where the YAML files are: $HIPWALK_CONFIG_DIR, the installed share, or the source tree."""
    env = os.environ.get("HIPWALK_CONFIG_DIR")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    # Source tree (also reached through colcon's --symlink-install links).
    for parent in here.parents:
        candidate = parent / "src" / "hipwalk_bringup" / "config"
        if candidate.is_dir():
            return candidate
        candidate = parent / "hipwalk_bringup" / "config"
        if candidate.is_dir():
            return candidate
    # Installed: <prefix>/lib/pythonX/site-packages/hipwalk_control -> <prefix>/share
    for parent in here.parents:
        candidate = parent / "share" / "hipwalk_bringup" / "config"
        if candidate.is_dir():
            return candidate
    # Merged or isolated colcon install: sibling package prefix.
    for parent in here.parents:
        candidate = parent / "hipwalk_bringup" / "share" / "hipwalk_bringup" / "config"
        if candidate.is_dir():
            return candidate
    raise ConfigError("cannot find hipwalk_bringup/config; set HIPWALK_CONFIG_DIR")


def driver_section(config_dir: str | Path | None = None) -> dict[str, Any]:
    """The ``driver`` section of :data:`DRIVER_FILE` (e.g. ``watchdog_ms``), unvalidated."""
    directory = Path(config_dir) if config_dir is not None else default_config_dir()
    return load_sections([directory / DRIVER_FILE])["driver"]


def load_config(config_dir: str | Path | None = None, overrides: Mapping[str, Any] | None = None,
                extra_files: list[str | Path] | None = None) -> Config:
    """Load every YAML file of the configuration folder into a :class:`Config`.

    Parameters
    ----------
    config_dir
        Folder holding robot.yaml, actuator.yaml, gains.yaml, gaits.yaml and
        sim.yaml; default :func:`default_config_dir`.
    overrides
        Dotted keys to replace, e.g. ``{"gait.name": "brisk"}``.
    extra_files
        Further parameter files merged on top, in order.
    """
    directory = Path(config_dir) if config_dir is not None else default_config_dir()
    paths = [directory / name for name in CONFIG_FILES]
    for path in paths:
        _require(path.is_file(), f"missing configuration file {path}")
    paths += [Path(p) for p in (extra_files or [])]
    sections = load_sections(paths)
    for dotted, value in (overrides or {}).items():
        apply_override(sections, dotted, value)
    return config_from_sections(sections)


def apply_override(sections: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``sections[a][b]... = value`` for a dotted key ``a.b...`` that must exist."""
    keys = dotted.split(".")
    node = sections
    for key in keys[:-1]:
        _require(isinstance(node, dict) and key in node, f"unknown parameter {dotted!r}")
        node = node[key]
    _require(isinstance(node, dict) and keys[-1] in node, f"unknown parameter {dotted!r}")
    node[keys[-1]] = value


# --- Command-line values (-p NAME:=VALUE) --------------------------------
# rcl (ROS 2's C client library) reads a -p value as YAML, but types a plain
# scalar by its own rules, not by YAML's: "1e3", "nan" and "inf" are doubles,
# "010" is octal, "y" is true, "1_000", "null" and "~" are strings, and an
# overflowing number is a string. A node's parameter is what rcl made of it, so
# bringup's check before it starts anything must read the value the same way.

_RCL_TRUE = frozenset(("Y", "y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"))
_RCL_FALSE = frozenset(("N", "n", "no", "No", "NO", "false", "False", "FALSE", "off", "Off",
                        "OFF"))
#: C's strtoll(value, 0): decimal, 0x hexadecimal, 0 octal.
_C_INTEGER = re.compile(r"[+-]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")
#: C's strtod: decimal, hexadecimal (0x1.8p3), inf, infinity, nan, nan(chars).
_C_DOUBLE = re.compile(r"[+-]?((\d+\.?\d*|\.\d+)([eE][+-]?\d+)?"
                       r"|0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)([pP][+-]?\d+)?"
                       r"|inf(inity)?|nan(\([0-9A-Za-z_]*\))?)", re.IGNORECASE)
#: YAML's own spellings of infinity and NaN, which rcl accepts besides strtod's.
_YAML_SPECIAL = {f"{sign}.{word}": value for sign, factor in (("", 1.0), ("+", 1.0), ("-", -1.0))
                 for word, value in (("inf", factor * math.inf), ("Inf", factor * math.inf),
                                     ("INF", factor * math.inf))}
_YAML_SPECIAL.update({".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan})


def _rcl_scalar(text: str) -> bool | int | float | str:
    """A plain scalar typed as rcl types it: bool, int64, double, else the string itself."""
    if text in _RCL_TRUE:
        return True
    if text in _RCL_FALSE:
        return False
    if _C_INTEGER.fullmatch(text):
        digits = text.lstrip("+-")
        base = 16 if digits[:2] in ("0x", "0X") else 8 if digits.startswith("0") else 10
        value = int(digits, base) * (-1 if text.startswith("-") else 1)
        if -2 ** 63 <= value < 2 ** 63:
            return value  # else strtoll overflows and rcl tries a double
    if text in _YAML_SPECIAL:
        return _YAML_SPECIAL[text]
    if _C_DOUBLE.fullmatch(text) and "_" not in text:
        body = text.lstrip("+-")
        if body[:3].lower() in ("inf", "nan"):
            return float(text) if body[:3].lower() == "inf" else math.nan
        exact = _exact_value(text)
        try:
            value = float(exact)
        except OverflowError:
            return text
        # strtod reports overflow, and an underflow that is not exact (ERANGE): rcl
        # then keeps the string.
        if math.isinf(value) or (abs(value) < sys.float_info.min and Fraction(value) != exact):
            return text
        return value
    return text


def _exact_value(text: str) -> Fraction:
    """The exact number a decimal or hexadecimal (``0x1.8p3``) floating literal writes."""
    body = text.lstrip("+-")
    sign = -1 if text.startswith("-") else 1
    if body[:2] not in ("0x", "0X"):
        return sign * Fraction(body)
    mantissa, _, exponent = body[2:].lower().partition("p")
    whole, _, fraction = mantissa.partition(".")
    digits = int(whole + fraction or "0", 16)
    return sign * Fraction(digits, 16 ** len(fraction)) * Fraction(2) ** int(exponent or "0")


class _RclValueLoader(yaml.SafeLoader):
    """Composes a -p value; a plain scalar keeps the tag ``!plain`` (typed by :func:`_rcl_scalar`)."""

    def resolve(self, kind, value, implicit):  # noqa: D102 - PyYAML's hook
        if kind is yaml.ScalarNode and implicit[0]:
            return "!plain"
        return super().resolve(kind, value, implicit)


def _rcl_node_value(node: yaml.Node, where: str) -> Any:
    if isinstance(node, yaml.ScalarNode):
        explicit_string = node.tag == "tag:yaml.org,2002:str" and node.style is None  # !!str 5
        if node.style in ("'", '"') or explicit_string:
            return node.value
        _require(node.value != "", f"{where}: no value")
        return _rcl_scalar(node.value)
    if isinstance(node, yaml.SequenceNode):
        _require(len(node.value) > 0, f"{where}: no value (an empty list)")
        _require(all(isinstance(item, yaml.ScalarNode) for item in node.value),
                 f"{where}: a list of lists is not a parameter value")
        items = [_rcl_node_value(item, where) for item in node.value]
        _require(len({type(item) for item in items}) == 1,
                 f"{where}: the items of a list must be of one type (bool, integer, double "
                 f"or string), got {items!r}")
        return items
    raise ConfigError(f"{where}: a mapping is not a parameter value")


def ros_parameter_value(text: str, where: str = "value") -> Any:
    """The value a node gets for ``-p name:=text``, as rcl reads it.

    Parameters
    ----------
    text : str
        What follows ``:=``.
    where : str
        Names the value in an error (e.g. ``-p trajectory.lambda_per_s:=abc``).

    Returns
    -------
    bool, int, float, str or list
        A quoted scalar is a string; a plain one is typed by rcl's rules
        (see above); a list holds items of one type.

    Raises
    ------
    ConfigError
        One line: rcl refuses the value (not YAML, empty, a mapping, a list
        of mixed types).
    """
    try:
        node = yaml.compose(text, Loader=_RclValueLoader)
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{where}: not a valid value ({problem})") from None
    _require(node is not None, f"{where}: no value")
    return _rcl_node_value(node, where)


#: The first part of a configuration parameter's name (``trajectory.lambda_per_s``).
CONFIG_PREFIXES = frozenset(SECTIONS) | {"gait", "gaits"}


def parameter_overrides(items: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """The configuration keys among ``-p NAME:=VALUE`` items, valued as a node gets them.

    Items that name no configuration key (``use_sim_time``, ``timing_mode``,
    ``driver.port``) are a node's own and left out; pass the result to
    :func:`load_config` as ``overrides`` to validate the configuration the
    nodes will build.

    Raises
    ------
    ConfigError
        One line: an item without ``:=``, or a value rcl would refuse
        (:func:`ros_parameter_value`).
    """
    overrides: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition(":=")
        _require(bool(sep) and bool(name), f"-p {item}: expected NAME:=VALUE")
        if "." in name and name.split(".", 1)[0] in CONFIG_PREFIXES:
            overrides[name] = ros_parameter_value(text, f"-p {item}")
    return overrides


def replace(obj: Any, **changes: Any) -> Any:
    """``dataclasses.replace`` that re-runs validation (frozen dataclasses stay frozen)."""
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


def kernel_params(obj: Any) -> tuple:
    """Flat NamedTuple of a parameter dataclass, for the compiled kernels.

    Float fields keep their names; ``leg_model`` becomes ``leg_model_id``
    (index into :data:`LEG_MODELS`) and ``controller`` ``controller_id``
    (index into :data:`CONTROLLERS`); ``Gait.name`` and derived fields
    (``Gait.fourier``) are dropped; booleans become 0.0/1.0; properties
    listed for the class are added.
    """
    import collections

    cls = type(obj)
    names: list[str] = []
    values: list[float] = []
    for f in fields(obj):
        value = getattr(obj, f.name)
        if f.name in _ENCODED:
            kernel_name, ids = _ENCODED[f.name]
            names.append(kernel_name)
            values.append(ids[value])
        elif isinstance(value, str) or f.name == "named" or f.metadata.get("derived"):
            continue
        else:
            names.append(f.name)
            values.append(float(value))
    for extra in _KERNEL_EXTRAS.get(cls, ()):
        names.append(extra)
        values.append(float(getattr(obj, extra)))
    if cls not in _KERNEL_TYPES:
        kernel_type = collections.namedtuple(cls.__name__ + "K", names)
        # Make the type importable as hipwalk_control.core.params.<Name>K: numba's
        # on-disk cache pickles argument types, and a class that cannot be found
        # by name is pickled by value, so every process would see a "new" type,
        # miss the cache and recompile every kernel.
        globals()[kernel_type.__name__] = kernel_type
        _KERNEL_TYPES[cls] = kernel_type
    return _KERNEL_TYPES[cls](*values)
