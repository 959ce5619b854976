"""The rig check's judgments: sensor frames in, pass/fail lines out (no ROS, no I/O).

``rig_check`` (:mod:`hipwalk_driver.tools.rig_check`) runs a fixed sequence
on the Arduino over the serial link and hands what the Arduino sent back
(:class:`~hipwalk_driver.core.codec.SensorFrame`, the calibration applied where a
value is judged in SI units) to the functions here, one per line of its
table. Every time is taken from the Arduino's own clock (the frames'
``t_us``, differences modulo 2^32) and sequence numbers, never the host's:
a loaded host must not fail a healthy rig. The limits are the ``rig_check``
section of ``src/hipwalk_bringup/config/rig_check.yaml``
(:class:`RigCheckLimits`).

What a frame's status can tell, and how finely: the Arduino reports its
valves' state (``safe_mask``, ``watchdog_mask``) and the last command it
applied (``cmd_seq``) once per frame, so a time between two such events is
known to within one frame interval on each side (:func:`judge_watchdog`).
"""
from __future__ import annotations

import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

from hipwalk_control.core import params as P
from hipwalk_control.core.config import check_section, read_schema
from hipwalk_control.core.param_schema import check_values
from hipwalk_control.core.params import ConfigError
from hipwalk_driver.core import codec
from hipwalk_driver.core.calibration import SENSORS, LegCalibration

SECTION = "rig_check"
#: The limits' file in the configuration folder.
LIMITS_FILE = "rig_check.yaml"
#: Which way the piston moves for a valve current above its centre: the model's
#: convention (src/hipwalk_control/hipwalk_control/core/pneumatics.py: spool u > 0 opens supply -> chamber 1,
#: whose pressure extends the piston, x growing; docs/MODEL.md).
PISTON_DIRECTION_ABOVE_CENTRE = +1
#: The SI unit of each sensor (hipwalk_control.core.safety.SENSOR_FIELDS, frame order).
_SENSOR_UNITS = ("Pa", "Pa", "m", "rad")
_U32 = 0xFFFFFFFF


@dataclass(frozen=True)
class RigCheckLimits:
    """The ``rig_check`` section of rig_check.yaml (parameters.schema.yaml, section
    ``rig_check``, declares each field and its range; :func:`load_limits` checks them)."""

    connect_timeout_s: float
    frame_timeout_s: float
    rest_frames: int
    sensor_noise_max_counts: float
    rate_tolerance: float
    jitter_max_us: float
    frames_lost_max_fraction: float
    enable_frames: int
    watchdog_wait_ms: float
    watchdog_slack_ms: float
    estop_safe_max_ms: float
    estop_hold_frames: int
    valve_step_a: float
    valve_time_max_s: float
    valve_travel_m: float
    valve_end_margin_m: float
    valve_min_travel_m: float
    valve_noise_factor: float
    settle_frames: int



def load_limits(path: str | Path, params_files: Sequence[str | Path] = (),
                schema_dir: str | Path | None = None) -> RigCheckLimits:
    """The limits: the file ``path`` (a rig_check.yaml, :data:`LIMITS_FILE`), then each
    of ``params_files`` that has a ``rig_check`` section (its keys replace those;
    unknown keys refused), checked against the schema of ``schema_dir`` (default:
    the folder of ``path``).

    Raises
    ------
    ConfigError
        One line: a missing or unreadable file, an unknown key, a value the
        schema refuses, or a schema section that does not declare exactly the
        fields of :class:`RigCheckLimits`.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"missing configuration file {path}")
    schema = read_schema(path.parent if schema_dir is None else schema_dir)
    check_section(schema, SECTION, RigCheckLimits)
    sections = P.load_sections([path])
    if SECTION not in sections:
        raise ConfigError(f"{path}: no '{SECTION}' section")
    section = dict(sections[SECTION])
    for given in params_files:
        override = P.load_sections([Path(given)]).get(SECTION)
        if override is None:
            continue
        if not isinstance(override, Mapping):
            raise ConfigError(f"{given}: section 'rig_check' is not a mapping")
        for key, value in override.items():
            P.apply_override({SECTION: section}, f"{SECTION}.{key}", value)
    return P.build_section(RigCheckLimits, section, SECTION,
                           lambda values: check_values(schema[SECTION], values, SECTION))


@dataclass(frozen=True)
class Line:
    """One line of the table."""

    check: str
    measured: str
    limit: str
    passed: bool


def not_run(check: str, limit: str, why: str) -> Line:
    """A line whose check could not run (it fails: nothing was shown to pass)."""
    return Line(check, f"not run: {why}", limit, False)


def format_table(lines: Sequence[Line]) -> str:
    """The pass/fail table (check, measured, limit, PASS/FAIL), one line per check."""
    head = ("check", "measured", "limit", "result")
    rows = [head] + [(x.check, x.measured, x.limit, "PASS" if x.passed else "FAIL") for x in lines]
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    out = ["  ".join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip()
           for row in rows]
    out.insert(1, "  ".join("-" * width for width in widths))
    return "\n".join(out)


def _dt_us(later: int, earlier: int) -> int:
    """Arduino microseconds from ``earlier`` to ``later`` (the clock wraps at 2^32)."""
    return (later - earlier) & _U32


def _dseq(later: int, earlier: int) -> int:
    return (later - earlier) & _U32


def _first_echo(frames: Sequence[codec.SensorFrame], seq: int) -> codec.SensorFrame | None:
    """The first of ``frames`` whose status echoes a command for frame ``seq`` or a later
    one as applied (``cmd_seq``, modulo 2^32); None if none does."""
    return next((f for f in frames if _dseq(f.cmd_seq, seq) < 1 << 31), None)


# --- sensors at rest ----------------------------------------------------------------

def judge_sensors(frames: Sequence[codec.SensorFrame], leg: int, calibration: LegCalibration,
                  ranges_si: Sequence[tuple[float, float]], adc_bits: int,
                  limits: RigCheckLimits) -> list[Line]:
    """One line per sensor of leg slot ``leg``: alive and within range at rest.

    A sensor fails when any count of the window is at a rail of the ADC (0 or
    2^adc_bits - 1: an open, shorted or saturated input cannot be told from a
    reading there), when its mean in SI units is outside its range
    (``ranges_si``, per sensor in frame order: what the sensors can report,
    :func:`hipwalk_control.core.safety.sample_limits`; a pressure must also be
    above 0 Pa absolute), or when its standard deviation exceeds
    ``sensor_noise_max_counts`` (a floating input). A sensor stuck at a count
    inside its range passes here; for the piston the valve test catches it.
    """
    top = (1 << adc_bits) - 1
    limit_counts = f"counts in 1..{top - 1}, noise <= {limits.sensor_noise_max_counts:g}"
    lines = []
    for index, name in enumerate(SENSORS):
        check = f"sensor leg{leg} {name}"
        low, high = ranges_si[index]
        unit = _SENSOR_UNITS[index]
        limit = f"{limit_counts}, mean in [{low:.4g}, {high:.4g}] {unit}"
        counts = [frame.legs[leg][index] for frame in frames]
        if not counts:
            lines.append(not_run(check, limit, "no frame"))
            continue
        mean_counts = statistics.fmean(counts)
        noise = statistics.pstdev(counts)
        value = getattr(calibration, name).to_value(mean_counts)
        rails = sum(1 for c in counts if c <= 0 or c >= top)
        problems = []
        if rails:
            problems.append(f"{rails} of {len(counts)} at a rail (0/{top})")
        if not low <= value <= high or (unit == "Pa" and value <= 0.0):
            problems.append("out of range")
        if noise > limits.sensor_noise_max_counts:
            problems.append("noisy")
        measured = (f"mean {mean_counts:.1f} counts = {value:.4g} {unit}, noise {noise:.2f}"
                    + (f" ({'; '.join(problems)})" if problems else ""))
        lines.append(Line(check, measured, limit, not problems))
    return lines


# --- the stream -----------------------------------------------------------------------

def judge_stream(frames: Sequence[codec.SensorFrame], period_us: int,
                 limits: RigCheckLimits) -> list[Line]:
    """Sample rate, jitter and losses of the stream, on the Arduino's clock.

    * rate: frames the Arduino counted (``seq``) per second of its clock
      (``t_us``) over the window, against ``1e6 / period_us``;
    * jitter: the largest distance of a sample instant from the mean
      period's grid, step by step (a step over lost frames is divided by the
      frames it spans), against ``jitter_max_us``;
    * frames lost: sequence gaps plus frames flagged OVERRUN (a sample
      period the Arduino missed), against ``frames_lost_max_fraction``.
    """
    rate_hz = 1e6 / period_us
    rate_limit = f"{rate_hz:g} Hz +- {limits.rate_tolerance:.1%}"
    jitter_limit = f"<= {limits.jitter_max_us:g} us"
    lost_limit = f"<= {limits.frames_lost_max_fraction:.1%}"
    if len(frames) < 2:
        why = f"{len(frames)} frame(s)"
        return [not_run("sample rate", rate_limit, why), not_run("sample jitter", jitter_limit, why),
                not_run("frames lost", lost_limit, why)]
    span_seq = _dseq(frames[-1].seq, frames[0].seq)
    span_us = _dt_us(frames[-1].t_us, frames[0].t_us)
    lines = []
    if span_seq == 0 or span_us == 0:
        lines.append(Line("sample rate", f"{span_seq} frames in {span_us} us", rate_limit, False))
        mean_period_us = float(period_us)
    else:
        measured_hz = span_seq * 1e6 / span_us
        mean_period_us = span_us / span_seq
        lines.append(Line("sample rate", f"{measured_hz:.2f} Hz", rate_limit,
                          abs(measured_hz - rate_hz) <= limits.rate_tolerance * rate_hz))
    worst_us = 0.0
    for before, after in zip(frames, frames[1:]):
        steps = _dseq(after.seq, before.seq)
        if steps == 0 or steps >= 1 << 31:
            continue  # (the link drops duplicates and stale frames; nothing to judge)
        worst_us = max(worst_us, abs(_dt_us(after.t_us, before.t_us) / steps - mean_period_us))
    lines.append(Line("sample jitter", f"{worst_us:.1f} us off the {mean_period_us:.1f} us grid",
                      jitter_limit, worst_us <= limits.jitter_max_us))
    expected = span_seq + 1
    lost = expected - len(frames)
    overruns = sum(1 for frame in frames if frame.status & codec.STATUS_OVERRUN)
    share = (max(0, lost) + overruns) / expected
    lines.append(Line("frames lost", f"{max(0, lost)} lost, {overruns} OVERRUN of {expected}",
                      lost_limit, share <= limits.frames_lost_max_fraction))
    return lines


# --- the watchdog ---------------------------------------------------------------------

def judge_watchdog(frames: Sequence[codec.SensorFrame], leg: int, last_command_seq: int,
                   watchdog_ms: float, period_us: int, slack_ms: float) -> Line:
    """The Arduino's watchdog after the host's last command, from the status it sends.

    ``frames``: every frame from the one the last command answered
    (``seq == last_command_seq``) on, to one past the first that shows the
    watchdog's safe state. The firmware builds frame k's status (``cmd_seq``,
    ``safe_mask``, ``watchdog_mask``; its watchdog check) after sample k and
    before it can take sample k+1 (a sample is taken only once the one before
    it went out: docs/PROTOCOL.md, "Failsafe"), so that status is of a moment
    in [t_k, t_k+1) on the Arduino's clock, however late the loop got to it.
    The command took effect after the status of the last frame that does not
    echo it (E-1) and by that of the first that does (E); the leg went safe
    after the status of W-1, by that of W (the first safe with its watchdog
    bit). The time from command to safe state is therefore more than
    t_W-1 - t_E+1 and less than t_W+1 - t_E-1: the line fails only if it is
    certainly outside (``watchdog_ms``, ``watchdog_ms`` + one period +
    ``slack_ms``] (its earliest possible value at or past the bound's end, its
    latest at or before the watchdog's time), or if no frame shows the
    watchdog's safe state. ``slack_ms`` widens the bound's end by the
    firmware's work between a sample and its watchdog check (the ADC
    conversion and the frame: docs/PROTOCOL.md, "Failsafe"). A frame that is
    not there (the first or the last) counts one period away.
    """
    bit = 1 << leg
    bound_ms = watchdog_ms + period_us * 1e-3 + slack_ms
    check = f"watchdog leg{leg}"
    limit = f"safe in ({watchdog_ms:g}, {bound_ms:g}] ms"
    applied = next((i for i, f in enumerate(frames)
                    if f.cmd_seq == last_command_seq and not f.safe_mask & bit), None)
    if applied is None:
        return Line(check, "the last command never showed applied", limit, False)
    tripped = next((i for i in range(applied, len(frames)) if frames[i].safe_mask & bit), None)
    waited_ms = _dt_us(frames[-1].t_us, frames[applied].t_us) * 1e-3
    if tripped is None:
        return Line(check, f"still active {waited_ms:.1f} ms after the last command", limit, False)
    if not frames[tripped].watchdog_mask & bit:
        return Line(check, "went safe without the watchdog bit", limit, False)

    def t_us(index: int) -> int:
        """Frame ``index``'s t_us; one period before the first or after the last."""
        if index < 0:
            return frames[0].t_us - period_us
        if index >= len(frames):
            return frames[-1].t_us + period_us
        return frames[index].t_us

    elapsed_ms = _dt_us(t_us(tripped), t_us(applied)) * 1e-3
    earliest_ms = _dt_us(t_us(tripped - 1), t_us(applied + 1)) * 1e-3  # (tripped > applied)
    latest_ms = _dt_us(t_us(tripped + 1), t_us(applied - 1)) * 1e-3
    passed = earliest_ms < bound_ms and latest_ms > watchdog_ms
    return Line(check, f"safe {elapsed_ms:.1f} ms after the last command "
                       f"(status: {earliest_ms:.1f}..{latest_ms:.1f} ms)", limit, passed)


# --- the e-stop latch -------------------------------------------------------------------

@dataclass(frozen=True)
class EstopRecord:
    """What the e-stop test saw for the legs (frames in order, with the test's phases).

    ``enabled``: frames while centred commands enabled the legs (the last of
    them shows whether they were active); ``stop_seq``: the ``seq`` of the
    frame the e-stop (every enable bit cleared) answered; ``held``: frames
    from the e-stop until the reset, during which stale set-points (enable
    bit set, fresh bit clear) were sent every other frame; ``reset_seq``: the
    ``seq`` answered by the fresh command (the reset); ``released``: frames
    from the reset on.
    """

    enabled: tuple[codec.SensorFrame, ...]
    stop_seq: int
    held: tuple[codec.SensorFrame, ...]
    reset_seq: int
    released: tuple[codec.SensorFrame, ...]


def judge_estop(record: EstopRecord, leg: int, limits: RigCheckLimits) -> Line:
    """The e-stop latches on the Arduino: safe at once, held safe through stale
    set-points, released only by a fresh command (the host's reset).

    The host's e-stop (driver_node's ``~/estop``) clears every enable bit
    and forwards no command until ``~/reset``; what it relies on in the
    Arduino is that a cleared bit makes the leg safe at once and that a
    set-point without its fresh bit (as the driver sends another leg's) never
    brings it back. Times, on the Arduino's clock, from the first frame that
    echoes the e-stop's (or the reset's) command as applied (its ``cmd_seq``,
    as :func:`judge_watchdog` reads it) to the first frame that shows its
    effect: the Arduino's own reaction, not the host's or the line's delay
    (a loaded host must not fail a healthy rig).
    """
    bit = 1 << leg
    check = f"e-stop latch leg{leg}"
    limit = (f"safe <= {limits.estop_safe_max_ms:g} ms, held through "
             f"{limits.estop_hold_frames} stale set-points, fresh command releases "
             f"<= {limits.estop_safe_max_ms:g} ms")
    if not record.enabled or record.enabled[-1].safe_mask & bit:
        return Line(check, "the centred command did not enable the valve", limit, False)
    start = _first_echo(record.held, record.stop_seq)
    if start is None:
        return Line(check, "no frame echoes the e-stop's command as applied", limit, False)
    safe_at = next((f for f in record.held if _dseq(f.seq, start.seq) < 1 << 31
                    and f.safe_mask & bit), None)
    if safe_at is None:
        return Line(check, "never safe after the e-stop", limit, False)
    stop_ms = _dt_us(safe_at.t_us, start.t_us) * 1e-3
    after = [f for f in record.held if _dseq(f.seq, safe_at.seq) < 1 << 31]
    came_back = sum(1 for f in after if not f.safe_mask & bit)
    reset = _first_echo(record.released, record.reset_seq)
    active_at = None if reset is None else next(
        (f for f in record.released if _dseq(f.seq, reset.seq) < 1 << 31
         and not f.safe_mask & bit), None)
    release_ms = (None if active_at is None
                  else _dt_us(active_at.t_us, reset.t_us) * 1e-3)
    measured = (f"safe after {stop_ms:.1f} ms, active in {came_back} of {len(after)} frames "
                f"of stale set-points, "
                + ("not released by a fresh command" if release_ms is None
                   else f"released after {release_ms:.1f} ms"))
    passed = (stop_ms <= limits.estop_safe_max_ms and came_back == 0 and release_ms is not None
              and release_ms <= limits.estop_safe_max_ms)
    return Line(check, measured, limit, passed)


# --- valve directions -------------------------------------------------------------------

@dataclass(frozen=True)
class ValveRun:
    """One direction test: the valve current's sign, the piston before and after (m),
    how long the valve was driven (s, Arduino clock) and why it stopped."""

    sign: int
    start_m: float
    end_m: float
    driven_s: float
    stopped: str   # 'travel', 'end of stroke', 'time'


def judge_valve(runs: Sequence[ValveRun], leg: int, piston_noise_m: float,
                limits: RigCheckLimits) -> Line:
    """Each valve direction moves the piston the expected way
    (:data:`PISTON_DIRECTION_ABOVE_CENTRE`) by more than ``valve_min_travel_m``
    and ``valve_noise_factor`` times the piston's noise at rest."""
    need_m = max(limits.valve_min_travel_m, limits.valve_noise_factor * piston_noise_m)
    check = f"valve direction leg{leg}"
    up, down = ("+", "-") if PISTON_DIRECTION_ABOVE_CENTRE > 0 else ("-", "+")
    limit = f"+-{limits.valve_step_a * 1e3:g} mA: piston {up}/{down} > {need_m * 1e3:.2f} mm"
    if len(runs) != 2:
        return Line(check, f"{len(runs)} of 2 directions run", limit, False)
    parts = []
    passed = True
    for run in runs:
        moved_m = run.end_m - run.start_m
        expected = run.sign * PISTON_DIRECTION_ABOVE_CENTRE
        ok = moved_m * expected > need_m
        passed &= ok
        parts.append(f"{'+' if run.sign > 0 else '-'}: {moved_m * 1e3:+.2f} mm in "
                     f"{run.driven_s:.2f} s ({run.stopped})"
                     + ("" if ok else (" wrong way" if moved_m * expected < -need_m
                                       else " no motion")))
    return Line(check, "; ".join(parts), limit, passed)
