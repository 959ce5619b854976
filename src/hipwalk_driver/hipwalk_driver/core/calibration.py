"""Driver configuration and calibration (counts <-> SI units), from driver.yaml.

ROS-free. ``src/hipwalk_bringup/config/driver.yaml`` holds the driver's
parameters and, per leg slot of the Arduino (``leg0``, ``leg1``: the order
of the ``legs`` parameter), one linear calibration per sensor and for the
valve set-point::

    value = offset + gain * counts          (sensors: counts -> Pa, m, rad)
    counts = offset + gain * current        (valve: A -> DAC counts)

In the style of :mod:`hipwalk_control.core.params`: frozen dataclasses whose
field names equal the YAML keys, an unknown or missing key is a
:class:`~hipwalk_control.core.params.ConfigError`, never a silent default.
Every value is checked against the ``driver`` section of
``src/hipwalk_bringup/config/parameters.schema.yaml`` (:func:`driver_schema`
checks that section against the dataclasses' fields, both ways); the
dataclasses check only the relations between fields. driver.yaml is not one
of ``params.CONFIG_FILES`` (only the driver needs it);
:func:`load_driver_config` loads it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping

from hipwalk_control.core import params as P
from hipwalk_control.core.config import Schema, check_section, read_schema
from hipwalk_control.core.param_schema import EACH_LEG, check_values
from hipwalk_control.core.params import ConfigError
from hipwalk_control.core.safety import limit_current

from hipwalk_driver.core import codec, identity

DRIVER_FILE = P.DRIVER_FILE
SECTION = "driver"
#: The sensors of one leg in frame order (SensorFrame leg tuples, HipSensors fields).
SENSORS = ("chamber_1_pressure", "chamber_2_pressure", "piston_position", "knee_angle")
#: Serial bits per byte (8N1: start + 8 data + stop).
BITS_PER_BYTE = 10
#: Share of the baud rate the busier direction may use (the rest absorbs jitter and bursts).
MAX_LINK_LOAD = 0.75


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


class _Linear:
    """value = offset + gain * counts (sensors), or counts = offset + gain * value (valve).

    ``offset`` and ``gain`` name the first two fields whatever their unit-carrying
    names; they are looked up once (the conversions run per sample). That
    both are finite is the schema's check (:func:`driver_config_from_section`).
    """

    offset: float
    gain: float

    def __post_init__(self) -> None:
        offset_name, gain_name = fields(self)[0].name, fields(self)[1].name
        object.__setattr__(self, "offset", float(getattr(self, offset_name)))
        object.__setattr__(self, "gain", float(getattr(self, gain_name)))
        _require(self.gain != 0.0, f"{type(self).__name__}.{gain_name} must not be 0")


class _SensorLinear(_Linear):
    def to_value(self, counts: int) -> float:
        """SI value of an ADC reading."""
        return self.offset + self.gain * counts

    def to_counts(self, value: float, bits: int) -> int:
        """ADC reading of an SI value: the inverse map, rounded, clipped to 0 .. 2^bits - 1."""
        top = (1 << bits) - 1
        counts = math.floor((value - self.offset) / self.gain + 0.5)
        return min(top, max(0, counts))


@dataclass(frozen=True)
class PressureCalibration(_SensorLinear):
    """Chamber pressure sensor: p = offset_pa + gain_pa_per_count * counts (absolute Pa)."""

    offset_pa: float
    gain_pa_per_count: float


@dataclass(frozen=True)
class PositionCalibration(_SensorLinear):
    """Piston position sensor: x = offset_m + gain_m_per_count * counts (m from retracted)."""

    offset_m: float
    gain_m_per_count: float


@dataclass(frozen=True)
class AngleCalibration(_SensorLinear):
    """Knee angle sensor: theta2 = offset_rad + gain_rad_per_count * counts (rad, flexion < 0)."""

    offset_rad: float
    gain_rad_per_count: float


@dataclass(frozen=True)
class ValveCalibration(_Linear):
    """Valve set-point: counts = offset_counts + gain_counts_per_a * current (A)."""

    offset_counts: float
    gain_counts_per_a: float

    def to_counts(self, current_a: float, bits: int) -> int:
        """DAC counts for a valve current, rounded, clipped to 0 .. 2^bits - 1."""
        top = (1 << bits) - 1
        counts = math.floor(self.offset + self.gain * current_a + 0.5)
        return min(top, max(0, counts))

    def to_current(self, counts: int) -> float:
        """Valve current (A) of a DAC set-point (the inverse map, used by the emulator)."""
        return (counts - self.offset) / self.gain


_SENSOR_CLASSES = {"chamber_1_pressure": PressureCalibration,
                   "chamber_2_pressure": PressureCalibration,
                   "piston_position": PositionCalibration,
                   "knee_angle": AngleCalibration}


@dataclass(frozen=True)
class LegCalibration:
    """Every calibration of one leg slot of the Arduino."""

    chamber_1_pressure: PressureCalibration
    chamber_2_pressure: PressureCalibration
    piston_position: PositionCalibration
    knee_angle: AngleCalibration
    valve: ValveCalibration

    def to_si(self, counts: tuple[int, int, int, int]) -> tuple[float, float, float, float]:
        """(p1 Pa, p2 Pa, piston m, knee rad) of one leg's ADC counts (frame order)."""
        return (self.chamber_1_pressure.to_value(counts[0]),
                self.chamber_2_pressure.to_value(counts[1]),
                self.piston_position.to_value(counts[2]),
                self.knee_angle.to_value(counts[3]))

    def to_adc(self, p1_pa: float, p2_pa: float, piston_m: float, knee_rad: float,
               bits: int) -> tuple[int, int, int, int]:
        """ADC counts of SI values (the inverse calibration, used by the emulator)."""
        return (self.chamber_1_pressure.to_counts(p1_pa, bits),
                self.chamber_2_pressure.to_counts(p2_pa, bits),
                self.piston_position.to_counts(piston_m, bits),
                self.knee_angle.to_counts(knee_rad, bits))


@dataclass(frozen=True)
class DriverConfig:
    """The ``driver`` section of driver.yaml (see parameters.schema.yaml, section ``driver``).

    The ranges of the fields are the schema's (checked by
    :func:`driver_config_from_section`); built here are only the relations
    between fields.
    """

    port: str
    baud: int
    watchdog_ms: int
    stall_timeout_ms: float
    late_frame_ms: float
    late_warn_fraction: float
    reconnect_initial_s: float
    reconnect_max_s: float
    diagnostics_period_s: float
    adc_bits: int
    dac_bits: int
    current_min_a: float
    current_max_a: float
    identity_timeout_ms: float
    firmware_build_id: str
    calibration: tuple[LegCalibration, ...]

    def __post_init__(self) -> None:
        _require(isinstance(self.firmware_build_id, str),
                 f"driver.firmware_build_id must be a string, got {self.firmware_build_id!r}")
        try:
            identity.parse_build_id(self.firmware_build_id)
        except ValueError as exc:
            raise ConfigError(f"driver.firmware_build_id: {exc} ('' accepts any build)") from exc
        _require(self.reconnect_max_s >= self.reconnect_initial_s,
                 "driver.reconnect_max_s must be >= reconnect_initial_s")
        _require(self.current_max_a > self.current_min_a,
                 "driver.current_max_a must exceed current_min_a")
        _require(1 <= len(self.calibration) <= codec.MAX_LEGS,
                 f"driver.calibration must have 1..{codec.MAX_LEGS} leg slots")
        top = (1 << self.dac_bits) - 1
        for index, leg in enumerate(self.calibration):
            for current in (self.current_min_a, self.current_max_a):
                raw = leg.valve.offset + leg.valve.gain * current
                _require(-0.5 <= raw <= top + 0.5,
                         f"driver.calibration.leg{index}.valve maps {current} A to {raw:.1f} counts, "
                         f"outside the {self.dac_bits}-bit DAC range 0..{top}")

    def dac_range(self, leg: int) -> tuple[int, int]:
        """(low, high) DAC counts of the command limits of leg slot ``leg``."""
        valve = self.calibration[leg].valve
        a = valve.to_counts(self.current_min_a, self.dac_bits)
        b = valve.to_counts(self.current_max_a, self.dac_bits)
        return min(a, b), max(a, b)


def sanitize_current(current_a: float, config: DriverConfig) -> tuple[float | None, str]:
    """A valve current made safe to send (:func:`hipwalk_control.core.safety.limit_current`,
    the sim's rule too).

    Returns
    -------
    (current_a, problem) : tuple
        ``(None, 'non-finite')`` for NaN or infinity (the leg must go to its
        safe state), the current clamped to ``[current_min_a, current_max_a]``
        with ``'clamped'``, or the current unchanged with ``''``.
    """
    return limit_current(current_a, config.current_min_a, config.current_max_a)


def adc_out_of_range(legs: tuple[tuple[int, ...], ...], adc_bits: int) -> str:
    """'' if every ADC count of a sensor frame is in 0 .. 2^adc_bits - 1, else the first one
    that is not (a count the ADC cannot give: no sensor reading, never converted).

    Parameters
    ----------
    legs : tuple of tuple of int
        Per leg, the counts of :data:`SENSORS` (``SensorFrame.legs``).
    adc_bits : int
        The ADC's resolution (bits).
    """
    top = (1 << adc_bits) - 1
    if max(map(max, legs)) <= top:
        return ""
    for i, counts in enumerate(legs):
        for name, count in zip(SENSORS, counts):
            if count > top:
                return f"leg {i} {name} count {count} outside the {adc_bits}-bit ADC " \
                       f"range 0..{top}"
    return ""  # (not reached)


def required_bit_rate(n_legs: int, rate_hz: float) -> float:
    """Serial bit rate (bit/s) the busier direction needs at ``rate_hz``.

    Up: one sensor frame per sample. Down: up to one command frame per leg
    per sample (each leg's controller answers separately) plus nothing else
    in steady state.
    """
    up = codec.wire_size(codec.SENSOR_TYPE, n_legs)
    down = n_legs * codec.wire_size(codec.COMMAND_TYPE, n_legs)
    return max(up, down) * BITS_PER_BYTE * rate_hz


def check_bandwidth(baud: int, n_legs: int, rate_hz: float) -> None:
    """ConfigError unless ``baud`` carries the frames at ``rate_hz`` with margin."""
    need = required_bit_rate(n_legs, rate_hz)
    _require(baud * MAX_LINK_LOAD >= need,
             f"driver.baud = {baud} cannot carry {n_legs}-leg frames at {rate_hz:g} Hz: they need "
             f"{need:.0f} bit/s, at most {MAX_LINK_LOAD:.0%} of the baud rate (docs/PROTOCOL.md)")


def check_link_setup(driver: DriverConfig, n_legs: int, rate_hz: float,
                     centre_current_a: float) -> int:
    """ConfigError unless ``driver`` can serve ``n_legs`` legs at ``rate_hz``.

    The checks of every host of the link (driver_node, rig_check): a
    calibration slot per leg, a baud rate that carries the frames
    (:func:`check_bandwidth`), the valve's centre current (the safe state)
    within the command limits, a sample period of whole microseconds.

    Parameters
    ----------
    driver : DriverConfig
        The driver's configuration.
    n_legs : int
        Legs the Arduino serves.
    rate_hz : float
        The sample rate (control.rate_hz), Hz.
    centre_current_a : float
        The valve's centre current (actuator.valve_current_center_a), A.

    Returns
    -------
    int
        The sample period the configuration frame carries, us.
    """
    _require(len(driver.calibration) >= n_legs,
             f"driver.calibration has {len(driver.calibration)} slot(s) for {n_legs} legs")
    check_bandwidth(driver.baud, n_legs, rate_hz)
    _require(driver.current_min_a <= centre_current_a <= driver.current_max_a,
             f"the valve's centre current {centre_current_a} A (the safe state) is outside "
             f"driver.current_min_a .. current_max_a")
    period_us = 1e6 / rate_hz
    _require(abs(period_us - round(period_us)) <= 1e-6,
             f"control.rate_hz = {rate_hz} gives a sample period that is not a whole number of "
             f"microseconds")
    return round(period_us)


# --- Loading ----------------------------------------------------------------

def check_driver_schema(schema: Schema) -> None:
    """Refuse a schema whose ``driver`` sections do not declare exactly the dataclasses' fields.

    Raises
    ------
    ConfigError
        One line: a field without an entry or an entry without a field (as
        :func:`hipwalk_control.core.config.check_section`), a leg calibration
        of another sensor, or a watchdog ceiling other than the protocol's.
    """
    check_section(schema, SECTION, DriverConfig, {"calibration"})
    prefix = f"{SECTION}.calibration.{EACH_LEG}."
    declared = sorted(s[len(prefix):] for s in schema if s.startswith(prefix))
    expected = sorted((*SENSORS, "valve"))
    _require(declared == expected, f"parameters.schema.yaml: {prefix}*: the sections must be "
                                   f"{', '.join(expected)}, got {', '.join(declared)}")
    for name in SENSORS:
        check_section(schema, prefix + name, _SENSOR_CLASSES[name])
    check_section(schema, prefix + "valve", ValveCalibration)
    ceiling = dict(schema[SECTION]["watchdog_ms"].validation).get("lt_eq<>")
    _require(ceiling == (codec.WATCHDOG_CEILING_MS,),
             f"parameters.schema.yaml: driver.watchdog_ms: lt_eq<> must be "
             f"[{codec.WATCHDOG_CEILING_MS}] (hipwalk_driver/core/codec.py)")


def driver_schema(config_dir: str | Path) -> Schema:
    """The checked schema of the configuration folder ``config_dir`` (driver sections too).

    Raises
    ------
    ConfigError
        One line: any reason of :func:`hipwalk_control.core.config.read_schema`
        or :func:`check_driver_schema`.
    """
    schema = read_schema(config_dir)
    check_driver_schema(schema)
    return schema


def calibration_section(dotted: str) -> str:
    """The schema section of a calibration key (``driver.calibration.leg1.valve``:
    ``driver.calibration.__each_leg.valve``); any other section unchanged."""
    parts = dotted.split(".")
    if parts[:2] == [SECTION, "calibration"] and len(parts) > 2:
        parts[2] = EACH_LEG
    return ".".join(parts)


def driver_config_from_section(values: Mapping[str, Any], schema: Schema) -> DriverConfig:
    """Build a :class:`DriverConfig` from the ``driver`` section (a nested dict).

    Parameters
    ----------
    values : Mapping
        The section, as :func:`load_driver_sections` reads it.
    schema : Mapping
        :func:`driver_schema` of the configuration folder: every value is checked against it.

    Raises
    ------
    ConfigError
        One line: a missing or unknown key, a value the schema refuses, or
        fields that contradict each other.
    """
    _require(isinstance(values, Mapping), "driver section must be a mapping")
    values = dict(values)
    calibration = values.pop("calibration", None)
    _require(isinstance(calibration, Mapping) and calibration,
             "section 'driver': missing key(s) calibration")
    slots = sorted(calibration)
    _require(slots == [f"leg{i}" for i in range(len(slots))],
             f"driver.calibration slots must be leg0, leg1, ... in order, got {', '.join(slots)}")
    legs = []
    for slot in slots:
        body = calibration[slot]
        _require(isinstance(body, Mapping), f"driver.calibration.{slot} must be a mapping")
        names = set(SENSORS) | {"valve"}
        unknown, missing = set(body) - names, names - set(body)
        _require(not unknown, f"driver.calibration.{slot}: unknown key(s) {', '.join(sorted(unknown))}")
        _require(not missing, f"driver.calibration.{slot}: missing key(s) {', '.join(sorted(missing))}")
        parts = {name: _build_checked(schema, _SENSOR_CLASSES.get(name, ValveCalibration),
                                      body[name], f"driver.calibration.{slot}.{name}")
                 for name in (*SENSORS, "valve")}
        legs.append(LegCalibration(**parts))
    names = {f.name for f in fields(DriverConfig)} - {"calibration"}
    unknown, missing = set(values) - names, names - set(values)
    _require(not unknown, f"section 'driver': unknown key(s) {', '.join(sorted(unknown))}")
    _require(not missing, f"section 'driver': missing key(s) {', '.join(sorted(missing))}")
    check_values(schema[SECTION], values, SECTION)
    kwargs: dict[str, Any] = {}
    for f in fields(DriverConfig):
        if f.name in values:
            value = values[f.name]
            # YAML writes 2 for 2.0; float fields hold floats (as params.build_section does).
            if f.type == "float" and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            kwargs[f.name] = value
    try:
        return DriverConfig(calibration=tuple(legs), **kwargs)
    except TypeError as exc:  # a value of the wrong type reaching a comparison
        raise ConfigError(f"section 'driver': {exc}") from exc


def _build_checked(schema: Schema, cls: type, values: Any, section: str) -> Any:
    specs = schema[calibration_section(section)]
    return P.build_section(cls, values, section, lambda v: check_values(specs, v, section))


def load_driver_sections(path: str | Path) -> dict[str, Any]:
    """The ``driver`` section of the file ``path`` (a driver.yaml) as a nested dict."""
    path = Path(path)
    _require(path.is_file(), f"missing driver configuration file {path}")
    sections = P.load_sections([path])
    _require(SECTION in sections, f"{path}: no '{SECTION}' section")
    return sections[SECTION]


def load_driver_config(path: str | Path, overrides: Mapping[str, Any] | None = None,
                       schema_dir: str | Path | None = None) -> DriverConfig:
    """Load driver.yaml into a :class:`DriverConfig`.

    Parameters
    ----------
    path
        The file (the configuration folder's ``driver.yaml``, :data:`DRIVER_FILE`).
    overrides
        Keys below ``driver`` to replace, dotted, e.g. ``{"watchdog_ms": 20}``.
    schema_dir
        The configuration folder whose parameters.schema.yaml checks the
        values (default: the folder of ``path``; a rig's own file elsewhere
        needs it).
    """
    schema = driver_schema(Path(path).parent if schema_dir is None else schema_dir)
    section = load_driver_sections(path)
    for dotted, value in (overrides or {}).items():
        P.apply_override(section, dotted, value)
    return driver_config_from_section(section, schema)


def load_driver_config_files(path: str | Path, params_files: list[str | Path],
                             overrides: Mapping[str, Any] | None = None,
                             schema_dir: str | Path | None = None) -> DriverConfig:
    """driver.yaml with the ``driver`` keys of parameter files on top, as the driver
    node takes them (``--params-file``).

    Parameters
    ----------
    path
        The driver.yaml (the configuration folder's, :data:`DRIVER_FILE`).
    params_files
        Parameter files in driver.yaml's layout, in order: each key a file
        sets replaces that key alone (a calibration file may carry one leg
        slot's sensors only); files without a ``driver`` section add nothing.
    overrides
        Dotted keys below ``driver`` applied last, e.g. ``{"port": "/dev/ttyACM0"}``.
    schema_dir
        The configuration folder whose parameters.schema.yaml checks the
        values (default: the folder of ``path``).

    Raises
    ------
    ConfigError
        A key the driver does not have, an unreadable file, an invalid result.
    """
    section = load_driver_sections(path)
    for given_path in params_files:
        given = P.load_sections([Path(given_path)]).get(SECTION)
        if given is None:
            continue
        _require(isinstance(given, Mapping), f"{given_path}: section 'driver' is not a mapping")
        for dotted, value in flatten(given).items():  # ('driver.a.b': the parameter's name)
            try:
                P.apply_override({SECTION: section}, dotted, value)
            except ConfigError as exc:
                raise ConfigError(f"{given_path}: {exc}") from None
    for dotted, value in (overrides or {}).items():
        P.apply_override(section, dotted, value)
    return driver_config_from_section(
        section, driver_schema(Path(path).parent if schema_dir is None else schema_dir))


def flatten(section: Mapping[str, Any], prefix: str = SECTION) -> dict[str, Any]:
    """Dotted ``driver.a.b`` -> value of every leaf of the section (ROS parameter names)."""
    flat: dict[str, Any] = {}

    def walk(key: str, value: Any) -> None:
        if isinstance(value, Mapping):
            for sub_key, sub in value.items():
                walk(f"{key}.{sub_key}", sub)
        else:
            flat[key] = value

    walk(prefix, section)
    return flat
