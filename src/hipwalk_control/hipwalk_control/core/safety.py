"""Fail-safe rules of the valve path, shared by the sim, the driver and the controllers.

No ROS in here. The safe state of a valve is the firmware's
(docs/PROTOCOL.md, "Failsafe"): spool centred (the valve current
``actuator.valve_current_center_a``), both chambers closed, the leg held by
the air it has.

* :class:`ValveGate`: one leg's valve as the sim node applies the commands,
  with the Arduino's rules: a command counts only if its current is finite;
  without a valid command for more than the watchdog (``driver.watchdog_ms``,
  the one number the driver sends to the Arduino) on the sim's own clock the
  valve goes safe, and commands bring it back; a latching e-stop holds it
  safe until reset. Every transition is an event with its stamps, so the
  time to the safe state is measured where it happens.
  A current outside the valve's range (``driver.current_min_a ..
  current_max_a``) is clamped (:func:`limit_current`, the driver's rule too)
  and counted.
* :func:`non_finite`: the first non-finite value of a message, by name, for
  the log line that names the source.
* :func:`unusable_sample`: why a controller cannot use a sensor sample
  (non-finite, outside its sensor's range or the lever geometry), naming the
  field, against the :class:`SampleLimits` of the configuration.
* :func:`unexpected_writers`: the publishers of a leg's valve command that
  are not its force controller (the sim and the driver report them, and
  refuse their commands if ``control.foreign_valve_commands`` says so).
* :func:`valve_message`, :func:`command_warnings`: the wording of a valve's
  diagnostics, one for the sim and the driver.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

from hipwalk_control.core.params import Config, kernel_params

#: How a safe valve is described everywhere (diagnostics, logs).
SAFE = "safe (spool centred)"
#: Why a valve is safe (ValveGate.reason, the driver's diagnostics).
IDLE, WATCHDOG, NON_FINITE, DISABLED, ESTOP = "idle", "watchdog", "non-finite", "disabled", "estop"
#: Safe because its commands are refused: an unexpected publisher writes them too.
FOREIGN = "foreign publisher"
COMMANDED = "commanded"
#: A command whose current was limited to the valve's range (applied, and counted).
CLAMPED = "clamped"


def non_finite(values: dict[str, float]) -> str | None:
    """``'name = value'`` of the first non-finite entry of ``values``, or None if all are finite."""
    for name, value in values.items():
        if not math.isfinite(value):
            return f"{name} = {value!r}"
    return None


#: The measured fields of a sensor sample (hipwalk_msgs/HipSensors).
SENSOR_FIELDS = ("chamber_1_pressure_pa", "chamber_2_pressure_pa", "piston_position_m",
                 "knee_angle_rad")


def non_finite_sample(sample) -> str | None:
    """:func:`non_finite` of the :data:`SENSOR_FIELDS` of ``sample`` (any object with them)."""
    return non_finite({name: getattr(sample, name) for name in SENSOR_FIELDS})


#: The chamber pressure fields: absolute pressures, so a usable one is > 0 (the
#: force law divides by them).
PRESSURE_FIELDS = SENSOR_FIELDS[:2]
_UNITS = {"_pa": "Pa", "_m": "m", "_rad": "rad"}


@dataclass(frozen=True)
class SampleLimits:
    """What a controller can use of a sensor sample (:func:`sample_limits` builds it).

    Parameters
    ----------
    ranges : mapping of str to (float, float)
        For each of :data:`SENSOR_FIELDS`, the lowest and highest usable
        value (SI units, the field's own); a pressure must be > 0 as well.
    """

    ranges: Mapping[str, tuple[float, float]]

    def __post_init__(self) -> None:
        # (name, low, high) in field order, the pressures' low bound above 0: one
        # comparison chain per field, and NaN fails it too (the check runs per sample).
        checks = []
        for name in SENSOR_FIELDS:
            low, high = self.ranges[name]
            if name in PRESSURE_FIELDS and low <= 0.0:
                low = math.nextafter(0.0, 1.0)
            checks.append((name, low, high))
        object.__setattr__(self, "_checks", tuple(checks))


def sample_limits(config: Config) -> SampleLimits:
    """The :class:`SampleLimits` of ``config``: what its sensors can report.

    Pressures within the pressure sensor's range (``sensors.pressure_min_pa ..
    pressure_max_pa``, and > 0: absolute, and the force law divides by them),
    the piston within its stroke (``0 .. actuator.stroke_m``), the knee
    within its sensor's range (``+- sensors.knee_range_rad / 2``), each
    widened by one count of the sensor's ADC (``sensors.adc_bits``): a
    reading at the end of a range, rounded by a calibration, is still a
    reading. Anything outside cannot come from the sensors (a driver bug, a
    foreign publisher). The piston range is narrowed to the lever geometry
    where the stroke reaches beyond it (:func:`hipwalk_control.core.geometry.theta1_from_piston`
    raises there).
    """
    sensors, actuator = config.sensors, config.actuator
    counts = float((1 << sensors.adc_bits) - 1)
    pressure_count = (sensors.pressure_max_pa - sensors.pressure_min_pa) / counts
    position_count = sensors.position_range_m / counts
    knee_count = sensors.knee_range_rad / counts
    pressure = (max(0.0, sensors.pressure_min_pa - pressure_count),
                sensors.pressure_max_pa + pressure_count)
    act = kernel_params(actuator)
    piston = (_inside_geometry(-position_count, actuator.stroke_m / 2, act),
              _inside_geometry(actuator.stroke_m + position_count, actuator.stroke_m / 2, act))
    return SampleLimits(ranges={
        "chamber_1_pressure_pa": pressure, "chamber_2_pressure_pa": pressure,
        "piston_position_m": piston,
        "knee_angle_rad": (-0.5 * sensors.knee_range_rad - knee_count,
                           0.5 * sensors.knee_range_rad + knee_count)})


def _inside_geometry(x_m: float, inside_m: float, act) -> float:
    """``x_m`` if the lever geometry inverts there, else the point nearest it, towards
    ``inside_m``, where it does (bisection; the geometry's domain is one interval)."""
    # Imported here: the geometry's kernels need numba, which the nodes that only
    # share this module's wording (bringup, the recorder) need not load.
    from hipwalk_control.core.geometry import theta1_from_piston

    def works(x: float) -> bool:
        try:
            theta1_from_piston(x, act)
        except ValueError:
            return False
        return True

    if works(x_m):
        return x_m
    good, bad = inside_m, x_m
    for _ in range(60):
        middle = 0.5 * (good + bad)
        good, bad = (middle, bad) if works(middle) else (good, middle)
    return good


def unusable_sample(sample, limits: SampleLimits) -> str | None:
    """Why a controller cannot use ``sample``, naming the field and its value; None if it can.

    The one validity check of every controller (trajectory and force node):
    a sample it cannot use is answered with the valve's safe state, never
    passed to a law (an absurd piston position made the lever geometry raise,
    and the exception ended the node).

    Parameters
    ----------
    sample : object
        Anything with the :data:`SENSOR_FIELDS` (hipwalk_msgs/HipSensors).
    limits : SampleLimits
        What is usable (:func:`sample_limits`).

    Returns
    -------
    str or None
        E.g. ``'piston_position_m = 6.4 m, outside [-9.775e-05, 0.1001] m'`` or
        ``'chamber_1_pressure_pa = nan, not finite'``; None for a usable sample.
    """
    for name, low, high in limits._checks:
        value = getattr(sample, name)
        if not low <= value <= high:  # NaN fails it too
            if not math.isfinite(value):
                return f"{name} = {value!r}, not finite"
            unit = next(u for suffix, u in _UNITS.items() if name.endswith(suffix))
            if name in PRESSURE_FIELDS and value <= 0.0:
                return f"{name} = {value!r} {unit}, not a positive absolute pressure"
            low, high = limits.ranges[name]
            return f"{name} = {value!r} {unit}, outside [{low:.4g}, {high:.4g}] {unit}"
    return None


def limit_current(current_a: float, current_min_a: float, current_max_a: float
                  ) -> tuple[float | None, str]:
    """The valve current a valve is given for a commanded one: the sim's and the driver's rule.

    Parameters
    ----------
    current_a : float
        The commanded current (A).
    current_min_a, current_max_a : float
        The valve's current range (``driver.current_min_a .. current_max_a``).

    Returns
    -------
    (current_a, problem) : tuple
        ``(None, NON_FINITE)`` for NaN or infinity (the leg goes to its safe
        state instead), the current clamped to the range with
        :data:`CLAMPED`, or the current unchanged with ``''``.
    """
    if not isinstance(current_a, (int, float)) or not math.isfinite(current_a):
        return None, NON_FINITE
    if current_a < current_min_a:
        return current_min_a, CLAMPED
    if current_a > current_max_a:
        return current_max_a, CLAMPED
    return float(current_a), ""


def unexpected_writers(writers: Iterable[str], expected: str) -> list[str]:
    """The publishers of a leg's valve command that should not command it.

    rclpy (7.1.6) does not say which publisher sent a message, so the sim and
    the driver judge the topic's publishers (``get_publishers_info_by_topic``).
    While the leg's force controller is among them, every other one is
    unexpected; without it, one publisher alone (a test or a tool commanding
    the leg) is accepted, and two or more are all unexpected.

    Parameters
    ----------
    writers : iterable of str
        Fully qualified node names of the topic's publishers, one per publisher.
    expected : str
        The leg's force controller (``/force_controller``, ``/left/force_controller``).

    Returns
    -------
    list of str
        The unexpected nodes, sorted, each once.
    """
    writers = list(writers)
    if expected in writers:
        return sorted({name for name in writers if name != expected})
    return sorted(set(writers)) if len(writers) > 1 else []


def command_warnings(clamped: int, current_min_a: float, current_max_a: float,
                     foreign: Sequence[str], refusing: bool) -> list[str]:
    """What a valve's diagnostics add to its message: clamped commands, unexpected publishers.

    Parameters
    ----------
    clamped : int
        Commands clamped since the last report.
    current_min_a, current_max_a : float
        The valve's current range (A).
    foreign : sequence of str
        The unexpected publishers (:func:`unexpected_writers`).
    refusing : bool
        Their commands are refused (``control.foreign_valve_commands: refuse``).

    Returns
    -------
    list of str
        One part per problem (none: nothing to warn about); any makes the valve WARN.
    """
    parts = []
    if clamped:
        parts.append(f"{clamped} command(s) outside {current_min_a:g} .. {current_max_a:g} A "
                     f"clamped since the last report")
    if foreign:
        parts.append(f"unexpected publisher(s) of the valve command: {', '.join(foreign)} "
                     + ("(every command refused while they publish)" if refusing
                        else "(commands applied: control.foreign_valve_commands is report)"))
    return parts


def valve_message(reason: str, watchdog_ms: float) -> str:
    """The diagnostics message of a valve in state ``reason`` (see the constants above)."""
    return {
        COMMANDED: "commanded",
        WATCHDOG: f"{SAFE}: no valid command for > {watchdog_ms:g} ms (watchdog)",
        NON_FINITE: f"{SAFE}: non-finite command refused",
        ESTOP: f"{SAFE}: e-stop latched (call the reset service)",
        DISABLED: f"{SAFE}: disabled by its controller",
        IDLE: f"{SAFE}: not commanded yet",
        FOREIGN: f"{SAFE}: commands refused while an unexpected publisher writes them",
    }[reason]


@dataclass
class ValveGate:
    """One leg's valve: what the plant gets each period, and why.

    Parameters
    ----------
    leg : str
        Leg name (for the events).
    watchdog_s : float
        Safe after more than this without a valid command (s, sim clock).
    period_s : float
        Control period (s): the sim clock is ``k * period_s``.
    current_min_a, current_max_a : float
        The valve's current range (``driver.current_min_a .. current_max_a``):
        a current outside is clamped (:func:`limit_current`) and counted.
    """

    leg: str
    watchdog_s: float
    period_s: float
    current_min_a: float = -math.inf
    current_max_a: float = math.inf
    reason: str = IDLE
    current_a: float | None = None
    last_valid_k: int | None = None
    estopped: bool = False
    refused: str = ""  # why the newest command was refused (NON_FINITE, FOREIGN), or ''
    clamped: bool = False  # the newest command's current was clamped
    counts: dict[str, int] = field(default_factory=lambda: {
        "commands": 0, "non_finite": 0, "clamped": 0, "foreign_refused": 0,
        "watchdog_trips": 0, "estops": 0})
    events: list[dict] = field(default_factory=list)

    def command(self, k: int, current_a: float, enable: bool) -> bool:
        """A command arrived while sample ``k`` was the newest; False if refused (non-finite).

        A finite current outside the valve's range is applied clamped
        (:attr:`clamped` says so, ``counts['clamped']`` counts it).
        """
        self.counts["commands"] += 1
        value, problem = limit_current(current_a, self.current_min_a, self.current_max_a)
        self.clamped = problem == CLAMPED
        if value is None:
            self.counts["non_finite"] += 1
            self.current_a = None
            self.refused = NON_FINITE
            return False
        if self.clamped:
            self.counts["clamped"] += 1
        self.refused = ""
        self.last_valid_k = k
        self.current_a = value if enable else None
        return True

    def refuse(self) -> None:
        """A command arrived that is refused for who publishes it (:data:`FOREIGN`): safe
        until the next command that is taken."""
        self.counts["commands"] += 1
        self.counts["foreign_refused"] += 1
        self.clamped = False
        self.current_a = None
        self.refused = FOREIGN

    def output(self, k: int) -> float | None:
        """The valve current for the period starting at sample ``k``; None: the safe state."""
        if self.estopped:
            self._to(k, ESTOP)
        elif self.refused:
            self._to(k, self.refused)  # held safe until the next valid command
        elif self.last_valid_k is None:
            self._to(k, IDLE)
        elif (k - self.last_valid_k) * self.period_s > self.watchdog_s + 1e-12:
            if self.reason != WATCHDOG:
                self.counts["watchdog_trips"] += 1
            self._to(k, WATCHDOG)
        elif self.current_a is None:
            self._to(k, DISABLED)
        else:
            self._to(k, COMMANDED)
        return self.current_a if self.reason == COMMANDED else None

    def estop(self, k: int) -> None:
        """Latch the safe state (until :meth:`reset`)."""
        if not self.estopped:
            self.counts["estops"] += 1
        self.estopped = True
        self._to(k, ESTOP)

    def reset(self, k: int) -> None:
        """Release the e-stop; the valve stays safe until the next valid command."""
        if self.estopped:
            self.estopped = False
            self.last_valid_k = None
            self.current_a = None
            self.refused = ""
            self._to(k, IDLE)

    def age_ms(self, k: int) -> float | None:
        """Sim time since the last valid command (ms), None if there was none."""
        return None if self.last_valid_k is None else (k - self.last_valid_k) * self.period_s * 1e3

    def _to(self, k: int, reason: str) -> None:
        if reason == self.reason:
            return
        was_safe = self.reason != COMMANDED
        self.reason = reason
        if was_safe and reason != COMMANDED:
            kind = "reason"  # safe before and after: only why changed
        else:
            kind = "active" if reason == COMMANDED else "safe"
        self.events.append({"event": kind, "leg": self.leg, "reason": reason, "k": k,
                            "sim_time_s": k * self.period_s, "elapsed_ms": self.age_ms(k),
                            "monotonic_ns": time.monotonic_ns()})


@dataclass
class SensorWatch:
    """Sensor loss as a controller sees it, on a monotonic clock (s).

    The stream is lost when no fresh sample (one newer than the last) came for
    more than ``timeout_s`` (``control.sensor_timeout_s``); the first fresh
    sample after that ends the loss. :meth:`check` and :meth:`fresh` report
    each edge once, so the node logs it once.
    """

    timeout_s: float
    last_s: float | None = None
    lost: bool = False
    losses: int = 0

    def fresh(self, now_s: float) -> bool:
        """A fresh sample arrived at ``now_s``; True if it ends a loss."""
        self.last_s = now_s
        if self.lost:
            self.lost = False
            return True
        return False

    def check(self, now_s: float) -> bool:
        """True once when the stream has just been lost (no fresh sample for > timeout_s)."""
        if self.lost or self.last_s is None or now_s - self.last_s <= self.timeout_s:
            return False
        self.lost = True
        self.losses += 1
        return True


@dataclass
class StartWatch:
    """What a controller has received before its first step, reported while it waits.

    A node that never starts must say what it waits for and what it has seen
    ("no sensor samples" is a dead link or an unmatched reader; "samples and
    torques, none paired" is a pairing fault), not only that it waits. The
    first report is due ``first_after_s`` after ``start_s`` (the node polls
    every quarter of a second: its first line comes within a second), then
    one every ``period_s`` until :attr:`started`.

    Parameters
    ----------
    inputs : tuple of str
        The inputs the node needs before it can step, by name
        (``'sensor samples'``, ``'hip torques'``).
    start_s : float
        When the node began to wait (s, monotonic clock).
    first_after_s, period_s : float
        Delay of the first report and least time between two (s).
    """

    inputs: tuple[str, ...]
    start_s: float
    first_after_s: float = 0.75
    period_s: float = 1.0
    started: bool = False
    counts: dict[str, int] = field(default_factory=dict)
    newest: dict[str, int] = field(default_factory=dict)
    next_report_s: float | None = None

    def received(self, name: str, sequence: int) -> None:
        """Input ``name`` arrived, for sample number ``sequence``."""
        self.counts[name] = self.counts.get(name, 0) + 1
        self.newest[name] = sequence

    def report(self, now_s: float) -> str | None:
        """The line to log at ``now_s``, if one is due (never once started)."""
        if self.next_report_s is None:
            self.next_report_s = self.start_s + self.first_after_s
        if self.started or now_s < self.next_report_s:
            return None
        self.next_report_s = now_s + self.period_s
        seen = [f"{self.counts[name]} {name} (newest for sample {self.newest[name]})"
                if self.counts.get(name) else f"no {name}" for name in self.inputs]
        unpaired = len(self.inputs) > 1 and all(self.counts.get(name) for name in self.inputs)
        return (f"still waiting after {now_s - self.start_s:.1f} s: received "
                + ", ".join(seen) + (", none paired" if unpaired else ""))
