"""Diagnostics of the serial link and of each leg's valve, from two snapshots (no ROS).

:func:`diagnose` turns two snapshots of the link
(:class:`~hipwalk_driver.core.link_status.LinkSnapshot`: now, and at the start
of the window) into OK/WARN/ERROR reports (:class:`Report`), which the
driver node (:mod:`hipwalk_driver.ros.driver_node`) publishes on ``/diagnostics``.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

from hipwalk_control.core import safety
from hipwalk_driver.core import codec, identity
from hipwalk_driver.core.calibration import DriverConfig
from hipwalk_driver.core.link_status import LinkCounters, LinkSnapshot, LinkState

OK, WARN, ERROR = 0, 1, 2  # the levels of diagnostic_msgs/DiagnosticStatus


@dataclass(frozen=True)
class Report:
    """One DiagnosticStatus to be: level (OK/WARN/ERROR), message, key-values."""

    name: str
    level: int
    message: str
    values: tuple[tuple[str, str], ...] = field(default_factory=tuple)


def diagnose(now: LinkSnapshot, before: LinkSnapshot | None, config: DriverConfig,
             legs: list[str], active: bool, node_name: str = "arduino_driver",
             estopped: bool = False) -> list[Report]:
    """Diagnostics of the link (one report) and of each leg's valve (one each).

    Levels: ERROR when no sensor data flows (port closed or lost, stream
    stalled, the Arduino refusing its configuration, frames of the wrong leg
    count, every frame of the window refused for an out-of-range ADC count);
    WARN when, within the window since ``before``, frames were corrupted (CRC
    or framing), lost (sequence gaps), late (more than
    ``late_warn_fraction``), refused for an out-of-range ADC count, dropped as
    duplicates or stale, or the Arduino reported refused frames or missed
    samples or restarted; OK otherwise. A valve is WARN when the driver is
    active but the Arduino holds it safe (watchdog expired, or its commands
    were NaN/inf), ERROR while the e-stop is latched (``estopped``).
    """
    c = now.counters
    w = {f.name: getattr(c, f.name) - (getattr(before.counters, f.name) if before else 0)
         for f in fields(LinkCounters)}
    frame = now.last_frame
    problems: list[str] = []
    level = OK
    if now.state == LinkState.DISCONNECTED:
        level = ERROR
        problems.append(f"port {now.port} not open: {now.last_error or 'opening'}"
                        f"{f'; retrying every {now.retry_s:g} s' if now.retry_s else ''}")
    elif now.state == LinkState.STALLED:
        level = ERROR
        problems.append(f"stream stalled: no valid frame for {now.since_valid_ms:.0f} ms")
    elif now.state == LinkState.WAITING:
        problems.append("port open, waiting for the first frame")
        level = WARN
    elif now.state == LinkState.IDENTIFYING:
        problems.append("port open, waiting for the firmware's identity")
        level = WARN
    elif now.state == LinkState.REFUSED:
        level = ERROR
        problems.append(f"firmware refused: {now.identity_refusal}; nothing but identity "
                        f"requests is sent to it, its valves stay safe")
    if w["wrong_frames"]:
        level = ERROR
        problems.append(f"{w['wrong_frames']} frame(s) refused: {now.last_error}")
    if frame is not None and now.state == LinkState.STREAMING \
            and not frame.status & codec.STATUS_CONFIGURED:
        level = ERROR
        problems.append("the Arduino is not configured (configuration refused?)")
    if w["adc_out_of_range"] and not w["frames"] and now.state == LinkState.STREAMING:
        level = ERROR
        problems.append(f"no sample published: {w['adc_out_of_range']} frame(s) refused, ADC "
                        f"count out of range ({now.last_refused})")
    window_frames = max(1, w["frames"])
    warn_parts = []
    if w["adc_out_of_range"] and (w["frames"] or now.state != LinkState.STREAMING):
        warn_parts.append(f"{w['adc_out_of_range']} frame(s) refused, ADC count out of range "
                          f"({now.last_refused})")
    if w["duplicate_frames"] or w["stale_frames"]:
        warn_parts.append(f"{w['duplicate_frames']} duplicate and {w['stale_frames']} stale "
                          f"frame(s) dropped")
    if w["arduino_resets"]:
        warn_parts.append(f"the Arduino restarted {w['arduino_resets']} time(s)")
    if w["crc_failures"] or w["framing_errors"]:
        warn_parts.append(f"{w['crc_failures']} CRC failure(s), {w['framing_errors']} framing "
                          f"error(s)")
    if w["sequence_gaps"]:
        warn_parts.append(f"{w['frames_lost']} frame(s) lost in {w['sequence_gaps']} gap(s)")
    if w["late_frames"] > config.late_warn_fraction * window_frames:
        warn_parts.append(f"{w['late_frames']} late frame(s) (> {config.late_frame_ms:g} ms)")
    if w["arduino_rx_errors"]:
        warn_parts.append(f"the Arduino refused {w['arduino_rx_errors']} frame(s)")
    if w["overruns"]:
        warn_parts.append(f"the Arduino missed samples {w['overruns']} time(s)")
    if w["disconnects"] or w["stalls"]:
        warn_parts.append(f"{w['disconnects']} disconnection(s), {w['stalls']} stall(s)")
    if warn_parts:
        level = max(level, WARN)
        problems += warn_parts
    message = "; ".join(problems) or "streaming"
    values = [("state", now.state.value), ("port", now.port), ("baud", str(now.baud))]
    values += [(f.name, str(getattr(c, f.name))) for f in fields(LinkCounters)]
    values += [(f"window_{k}", str(w[k])) for k in ("frames", "crc_failures", "framing_errors",
                                                    "frames_lost", "late_frames",
                                                    "duplicate_frames", "stale_frames",
                                                    "adc_out_of_range", "arduino_resets")]
    if now.last_refused:
        values.append(("last_adc_out_of_range", now.last_refused))
    if now.identity is not None:
        values += [("firmware_protocol_version", str(now.identity.version)),
                   ("firmware_board", codec.BOARD_NAMES.get(now.identity.board,
                                                            str(now.identity.board))),
                   ("firmware_legs", str(now.identity.n_legs)),
                   ("firmware_build_id", identity.format_build_id(now.identity.build_id))]
    if now.identity_refusal:
        values.append(("firmware_refused", now.identity_refusal))
    values.append(("ms_since_last_valid_frame", f"{now.since_valid_ms:.1f}"))
    if now.clock_offset_ms is not None:
        # Least (receive - stamp) seen: drifts when the Arduino's crystal and the host clock differ.
        values.append(("clock_least_delay_ms", f"{now.clock_offset_ms:.3f}"))
    if frame is not None:
        values += [("arduino_sequence", str(frame.seq)), ("arduino_t_us", str(frame.t_us)),
                   ("arduino_status", f"0x{frame.status:02x}")]
    reports = [Report(f"{node_name}: serial link", level, message, tuple(values))]
    for i, leg in enumerate(legs):
        bit = 1 << i
        name = f"{node_name}: {leg or 'hip'} valve"
        current = now.command_current_a[i] if i < len(now.command_current_a) else None
        age = now.command_age_ms[i] if i < len(now.command_age_ms) else None
        leg_values = [("estop", str(estopped)), ("enabled", str(now.enabled[i])),
                      ("command_current_a", "none" if current is None else f"{current:.6f}"),
                      ("ms_since_last_command", "none" if age is None else f"{age:.1f}")]
        if frame is None or now.state != LinkState.STREAMING:
            reports.append(Report(name, ERROR if active else WARN,
                                  "valve state unknown (no data); the Arduino's watchdog holds "
                                  "it safe when commands stop", tuple(leg_values)))
            continue
        safe = bool(frame.safe_mask & bit)
        watchdog = bool(frame.watchdog_mask & bit)
        leg_values += [("safe", str(safe)), ("watchdog_expired", str(watchdog))]
        if estopped:
            level, reason = ERROR, safety.ESTOP
        elif not safe:
            level, reason = OK, safety.COMMANDED
        elif not active:
            reports.append(Report(name, OK, f"{safety.SAFE}: driver inactive", tuple(leg_values)))
            continue
        elif watchdog:
            level, reason = WARN, safety.WATCHDOG
        elif w["commands_invalid"]:
            level, reason = WARN, safety.NON_FINITE
        else:
            reports.append(Report(name, OK, f"{safety.SAFE}: not commanded yet or disabled",
                                  tuple(leg_values)))
            continue
        reports.append(Report(name, level, safety.valve_message(reason, config.watchdog_ms),
                              tuple(leg_values)))
    return reports
