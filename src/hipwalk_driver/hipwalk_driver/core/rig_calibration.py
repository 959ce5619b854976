"""The rig calibration's arithmetic: measured points, linear fits, the valve's centre (no ROS).

What ``calibrate`` (:mod:`hipwalk_driver.tools.calibrate`) measures becomes
driver.yaml's calibration here (``src/hipwalk_bringup/config/driver.yaml``:
sensors value = offset + gain * counts, valve counts = offset + gain *
current):

* a sensor from two points, each the mean of many samples of its ADC
  counts with a known value (:func:`two_point`): ambient and one gauge
  reading for a chamber pressure, both end stops for the piston, the knee
  stop and one measured angle for the knee;
* the valve from the middle of its no-flow band in DAC counts
  (:func:`find_valve_centre`), which must be
  ``actuator.valve_current_center_a`` (:func:`valve_from_centre`); the
  gain of the V/I stage is not measured (it is kept from the base file).

What is physically impossible is refused with :class:`CalibrationRefused`,
one line naming the step: a saturated count, a span below
``calibrate.min_span_counts``, noise above ``calibrate.max_noise_fraction``
of the span, no flow anywhere in the valve search. The numbers are
``src/hipwalk_bringup/config/calibrate.yaml`` (:func:`load_settings`),
checked against the ``calibrate`` section of
``src/hipwalk_bringup/config/parameters.schema.yaml``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from hipwalk_control.core import params as P
from hipwalk_control.core.config import check_section, read_schema
from hipwalk_control.core.param_schema import check_values
from hipwalk_control.core.params import ConfigError

SETTINGS_FILE = "calibrate.yaml"
SECTION = "calibrate"


class CalibrationRefused(Exception):
    """A measurement the rig cannot have given (the message is one line, naming the step)."""


@dataclass(frozen=True)
class CalibrationSettings:
    """The ``calibrate`` section of calibrate.yaml (parameters.schema.yaml, section
    ``calibrate``, declares each field and its range; :func:`load_settings` checks them)."""

    first_frame_timeout_s: float
    settle_s: float
    average_s: float
    min_span_counts: float
    max_noise_fraction: float
    valve_search_a: float
    valve_coarse_step_a: float
    valve_precondition_s: float
    valve_settle_s: float
    valve_coarse_window_s: float
    valve_fine_window_s: float
    valve_edge_samples: int
    valve_flow_counts: float
    valve_retries: int

    def samples(self, seconds: float, rate_hz: float) -> int:
        """Samples in ``seconds`` of the Arduino's clock at ``rate_hz`` (at least 1)."""
        return max(1, round(seconds * rate_hz))


def load_settings(path: str | Path, schema_dir: str | Path | None = None) -> CalibrationSettings:
    """The file ``path`` (a calibrate.yaml, :data:`SETTINGS_FILE`) as :class:`CalibrationSettings`.

    Parameters
    ----------
    path : str or Path
        The file.
    schema_dir : str or Path, optional
        The configuration folder whose parameters.schema.yaml checks the
        values (default: the folder of ``path``).

    Raises
    ------
    ConfigError
        One line: the file or its section is missing, a key is unknown or
        missing, a value is out of the schema's range, or the schema's
        ``calibrate`` section does not declare exactly the fields.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"missing calibration settings file {path}")
    schema = read_schema(path.parent if schema_dir is None else schema_dir)
    check_section(schema, SECTION, CalibrationSettings)
    sections = P.load_sections([path])
    if SECTION not in sections:
        raise ConfigError(f"{path}: no '{SECTION}' section")
    return P.build_section(CalibrationSettings, sections[SECTION], SECTION,
                           lambda values: check_values(schema[SECTION], values, SECTION))


@dataclass(frozen=True)
class Point:
    """One step's samples of one ADC input: their mean and spread, in counts."""

    step: str           # the step that measured it (named in a refusal)
    mean_counts: float
    noise_counts: float  # 1-sigma spread of the samples
    samples: int


def measure_point(step: str, counts: np.ndarray, adc_bits: int) -> Point:
    """The :class:`Point` of one input's samples; refused if any sample is saturated.

    Parameters
    ----------
    step : str
        The step's name, for a refusal.
    counts : array of int
        The raw ADC counts of the input over the step.
    adc_bits : int
        ADC resolution (counts 0 .. 2^adc_bits - 1; either end is saturated).
    """
    values = np.asarray(counts, dtype=float)
    if values.size == 0:
        raise CalibrationRefused(f"{step}: no samples")
    top = (1 << adc_bits) - 1
    low, high = int(np.sum(values <= 0)), int(np.sum(values >= top))
    if low or high:
        where = f"0 in {low}" if low else f"{top} in {high}"
        raise CalibrationRefused(f"{step}: counts saturated ({where} of {values.size} samples): "
                                 f"the sensor is at the end of the ADC's range")
    return Point(step, float(values.mean()), float(values.std()), int(values.size))


def two_point(a: Point, value_a: float, b: Point, value_b: float, min_span_counts: float,
              max_noise_fraction: float) -> tuple[float, float]:
    """(offset, gain) of value = offset + gain * counts through two measured points.

    Parameters
    ----------
    a, b : Point
        The two points' counts.
    value_a, value_b : float
        Their known values (SI units: Pa, m, rad).
    min_span_counts : float
        The points must lie at least this far apart (ADC counts).
    max_noise_fraction : float
        Neither point's noise may exceed this share of the span.

    Raises
    ------
    CalibrationRefused
        Equal reference values, a span below ``min_span_counts``, or noise
        above ``max_noise_fraction`` of the span (the steps named).
    """
    if not (math.isfinite(value_a) and math.isfinite(value_b)) or value_a == value_b:
        raise CalibrationRefused(f"{a.step} and {b.step}: the two reference values must differ, "
                                 f"got {value_a!r} and {value_b!r}")
    span = abs(b.mean_counts - a.mean_counts)
    if span < min_span_counts:
        raise CalibrationRefused(
            f"{a.step} and {b.step}: span {span:.1f} counts ({a.mean_counts:.1f} to "
            f"{b.mean_counts:.1f}), below the minimum {min_span_counts:g}: is the sensor "
            f"connected and did the rig move between the steps?")
    for point in (a, b):
        if point.noise_counts > max_noise_fraction * span:
            raise CalibrationRefused(
                f"{point.step}: noise {point.noise_counts:.2f} counts (1 sigma) is more than "
                f"{max_noise_fraction:g} of the span {span:.1f} counts: the reading is not steady")
    gain = (value_b - value_a) / (b.mean_counts - a.mean_counts)
    return value_a - gain * a.mean_counts, gain


def valve_from_centre(centre_counts: float, gain_counts_per_a: float,
                      centre_current_a: float) -> tuple[float, float]:
    """(offset_counts, gain_counts_per_a) of the valve whose spool centre is at ``centre_counts``.

    The V/I stage's gain is kept; the offset puts ``centre_current_a``
    (``actuator.valve_current_center_a``) onto the measured centre.
    """
    return centre_counts - gain_counts_per_a * centre_current_a, gain_counts_per_a


# --- The valve's centre -------------------------------------------------------

#: Fine windows the pressures get to come to rest at one end of the search, at most.
STEADY_WINDOWS = 50


class ValveProbe(Protocol):
    """The valve and both chamber pressures of one leg (the tool's link, or a model in tests)."""

    def hold(self, dac_counts: int, samples: int) -> tuple[np.ndarray, bool]:
        """Command ``dac_counts`` for ``samples`` samples.

        Returns the chamber pressures' ADC counts over them (shape
        (samples, 2): chamber 1, chamber 2) and whether the Arduino held the
        valve safe in any of them (its watchdog or a refused command).
        """


class _ValveMadeSafe(Exception):
    """The Arduino held the valve safe during a probe: that side is searched again."""


@dataclass(frozen=True)
class ValveCentre:
    """The no-flow band of a valve, in DAC counts."""

    low_edge_counts: int     # the highest count, below the band, at which flow was seen
    high_edge_counts: int    # the lowest count, above the band, at which flow was seen

    @property
    def centre_counts(self) -> float:
        return 0.5 * (self.low_edge_counts + self.high_edge_counts)

    @property
    def width_counts(self) -> int:
        return self.high_edge_counts - self.low_edge_counts


@dataclass(frozen=True)
class ValveSearch:
    """How :func:`find_valve_centre` probes, in DAC counts and samples."""

    nominal_counts: int      # where the search is centred (the current calibration's centre)
    amplitude_counts: int    # half-width of the search
    coarse_counts: int       # coarse step (>= 1)
    low_counts: int          # the DAC range allowed (command limits)
    high_counts: int
    precondition_samples: int
    settle_samples: int
    coarse_samples: int
    fine_samples: int
    edge_samples: int
    flow_counts: float
    retries: int


def valve_search(settings: CalibrationSettings, rate_hz: float, nominal_counts: int,
                 gain_counts_per_a: float, dac_range: tuple[int, int]) -> ValveSearch:
    """The :class:`ValveSearch` of calibrate.yaml's currents and times for one valve."""
    samples = lambda seconds: settings.samples(seconds, rate_hz)  # noqa: E731
    return ValveSearch(
        nominal_counts=nominal_counts,
        amplitude_counts=max(2, round(abs(settings.valve_search_a * gain_counts_per_a))),
        coarse_counts=max(1, round(abs(settings.valve_coarse_step_a * gain_counts_per_a))),
        low_counts=dac_range[0], high_counts=dac_range[1],
        precondition_samples=samples(settings.valve_precondition_s),
        settle_samples=samples(settings.valve_settle_s) if settings.valve_settle_s else 0,
        coarse_samples=max(samples(settings.valve_coarse_window_s), 2 * settings.valve_edge_samples),
        fine_samples=max(samples(settings.valve_fine_window_s), 2 * settings.valve_edge_samples),
        edge_samples=settings.valve_edge_samples, flow_counts=settings.valve_flow_counts,
        retries=settings.valve_retries)


def find_valve_centre(probe: ValveProbe, search: ValveSearch, step: str = "valve",
                      progress: Callable[[str], None] | None = None) -> ValveCentre:
    """The valve's no-flow band: both chamber pressures steady between its edges.

    For each side: hold the far end of the search on the other side first
    until both pressures hold steady (the chambers filled one way, the
    piston on an end cap),
    then step towards this side, coarse, until the pressures start to move
    the other way; then the same again from the last quiet coarse count in
    steps of one count, from a coarse step before the last quiet coarse count
    (a short coarse window can miss a small flow). The first count that
    moves them twice in a row is that edge (the leg knocking the piston off
    its cap moves them for a moment; a movement not seen again by the fine
    sweep resumes the coarse one); the centre is midway between the edges. Each step of the command is
    at most one coarse step (the spool's overshoot stays below a count).

    Raises
    ------
    CalibrationRefused
        No flow at either end of the search (supply off?), no edge found
        within the search, or the valve made safe by the Arduino during more
        than ``search.retries`` searches of a side.
    """
    say = progress or (lambda text: None)
    state = {"command": search.nominal_counts}
    edges = {}
    for side in (+1, -1):
        for _attempt in range(search.retries + 1):
            try:
                edges[side] = _find_edge(probe, search, side, state, step, say)
                break
            except _ValveMadeSafe:
                say(f"{step}: the Arduino held the valve safe during the search; searching again")
        else:
            raise CalibrationRefused(
                f"{step}: the Arduino held the valve safe during {search.retries + 1} searches "
                f"(commands late: is the host overloaded?)")
    centre = ValveCentre(low_edge_counts=edges[-1], high_edge_counts=edges[+1])
    if centre.width_counts < 1:
        raise CalibrationRefused(f"{step}: no band without flow between counts "
                                 f"{centre.low_edge_counts} and {centre.high_edge_counts}")
    return centre


def _clip(search: ValveSearch, counts: int) -> int:
    return min(search.high_counts, max(search.low_counts, counts))


def _go(probe: ValveProbe, search: ValveSearch, state: dict, target: int) -> None:
    """Move the command to ``target`` in steps of at most one coarse step."""
    while state["command"] != target:
        delta = target - state["command"]
        state["command"] += max(-search.coarse_counts, min(search.coarse_counts, delta))
        _, safe = probe.hold(state["command"], max(1, search.settle_samples))
        if safe:
            raise _ValveMadeSafe()


def _movement(probe: ValveProbe, search: ValveSearch, counts: int, samples: int
              ) -> np.ndarray:
    """How far each chamber pressure moved (counts) while ``counts`` was held for ``samples``."""
    pressures, safe = probe.hold(counts, samples)
    if safe:
        raise _ValveMadeSafe()
    pressures = np.asarray(pressures, dtype=float)
    k = search.edge_samples
    return pressures[-k:].mean(axis=0) - pressures[:k].mean(axis=0)


def _find_edge(probe: ValveProbe, search: ValveSearch, side: int, state: dict, step: str,
               say: Callable[[str], None]) -> int:
    start = _clip(search, search.nominal_counts - side * search.amplitude_counts)
    end = _clip(search, search.nominal_counts + side * search.amplitude_counts)
    name = "high" if side > 0 else "low"

    def precondition() -> np.ndarray:
        # The movement from before the way to ``start`` (the chambers may fill on it) to its end.
        before, safe = probe.hold(state["command"], search.edge_samples)
        _go(probe, search, state, start)
        after, late = probe.hold(start, search.precondition_samples)
        if safe or late:
            raise _ValveMadeSafe()
        # Then until both pressures hold steady (the piston on its cap, the chambers full).
        for _ in range(STEADY_WINDOWS):
            if not np.any(np.abs(_movement(probe, search, start, search.fine_samples))
                          > search.flow_counts):
                break
        else:
            raise CalibrationRefused(f"{step}: the chamber pressures do not come to rest at "
                                     f"{start} counts (a leak, or the leg not free to move?)")
        k = search.edge_samples
        return np.asarray(after, dtype=float)[-k:].mean(axis=0) \
            - np.asarray(before, dtype=float).mean(axis=0)

    def flows(counts: int, samples: int, expected: np.ndarray) -> bool:
        _go(probe, search, state, counts)
        if search.settle_samples:
            probe.hold(counts, search.settle_samples)
        moved = _movement(probe, search, counts, samples)
        return bool(np.any(moved * expected > search.flow_counts))

    moved = precondition()
    # The flow of this side moves the pressures the other way round from the precondition's.
    # Chambers already filled that way (a side searched again, or the other side's result)
    # do not move: the direction seen before holds (the valve's wiring does not change).
    expected = -np.sign(np.where(np.abs(moved) > search.flow_counts, moved, 0.0))
    if np.count_nonzero(expected) == 1:
        # A chamber already at supply or ambient did not move; a 4-way valve fills one
        # chamber while it vents the other, so it moves against the other one (and the
        # chamber with the small volume on its end cap moves first: both are watched).
        expected = np.where(expected == 0.0, -expected[::-1], expected)
    seen = state.setdefault("expected", {})
    if np.any(expected):
        seen[side] = expected
    elif side in seen:
        expected = seen[side]
    elif -side in seen:
        expected = -seen[-side]
    else:
        raise CalibrationRefused(
            f"{step}: no flow at {start} counts (both chamber pressures steady at one end of the "
            f"search): is the supply on, and are both chambers connected to the valve?")
    say(f"{step}: searching the {name} edge from {start} counts")
    quiet = counts = start
    while True:
        found = None
        while counts != end:
            counts = counts + side * min(search.coarse_counts, abs(end - counts))
            if flows(counts, search.coarse_samples, expected):
                found = counts
                break
            quiet = counts
        if found is None:
            raise CalibrationRefused(f"{step}: no flow anywhere from {start} to {end} counts "
                                     f"(the {name} edge of the no-flow band is outside the search)")
        # A coarse probe's short window misses a small flow that a fine one sees: the fine
        # sweep starts a coarse step before the last quiet coarse count.
        precondition()
        counts = _clip(search, quiet - side * search.coarse_counts)
        if side * (counts - start) < 0:
            counts = start
        _go(probe, search, state, counts)
        last = _clip(search, found + side * search.coarse_counts)
        while counts != last:
            counts += side
            # Seen twice in a row: the leg knocking the piston off its cap moves the
            # pressures for a moment too, a flow goes on.
            if flows(counts, search.fine_samples, expected) \
                    and flows(counts, search.fine_samples, expected):
                say(f"{step}: {name} edge at {counts} counts")
                return counts
        # Not seen again: that was no flow; the coarse sweep goes on from there.
        say(f"{step}: the pressures moved at {found} counts but not again; searching on")
        precondition()
        _go(probe, search, state, counts)
        quiet = counts
