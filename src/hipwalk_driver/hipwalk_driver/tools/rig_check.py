"""rig_check: a fixed, safe check of a calibrated rig over the serial link, as a table.

    rig_check --port /dev/ttyACM0 [--legs 2] [--params-file my_rig.yaml]

Talks to the Arduino directly (:class:`hipwalk_driver.core.link.SerialLink`, the
driver's link; the driver must not run: a port held by another process is
refused), with the calibration as the driver takes it (driver.yaml, then
the ``driver`` keys of each ``--params-file``) and the limits of
``src/hipwalk_bringup/config/rig_check.yaml`` (a ``rig_check`` section of a
params file overrides them). In this order, each bounded by frames or by
the Arduino's clock (and every wait for a frame by ``frame_timeout_s`` of
wall clock):

1. link: the Arduino streams and takes the configuration;
2. at rest, valves safe, ``rest_frames`` frames: every sensor alive and
   within range; the stream's sample rate, jitter and losses from the
   Arduino's ``seq`` and ``t_us``;
3. watchdog, leg by leg: centred commands (no flow) enable the valve,
   then the host stops sending: the leg must show safe, watchdog bit set,
   within ``driver.watchdog_ms`` + one period (+ ``watchdog_slack_ms``,
   the firmware's conversion and framing time) of the last command;
4. e-stop latch: enabled again, then every enable bit cleared (the
   driver's e-stop), then stale set-points: safe at once, held, released
   only by a fresh command;
5. valve direction, leg by leg: ``valve_step_a`` above, then below the
   centre, each until the piston moved ``valve_travel_m``, came within
   ``valve_end_margin_m`` of an end, or ``valve_time_max_s`` passed.

Each check is announced as it starts (``rig_check: checking watchdog``).
Every command answers the newest frame the host has (:meth:`RigRun.newest`):
a host that lags behind the stream sends no burst of commands for old
frames. Between the checks, at the end, and on Ctrl-C every valve gets its safe
state (every enable bit cleared); the Arduino's watchdog holds it should
the host die. Judgments: :mod:`hipwalk_driver.core.rig_check`. Exit 0 if every
line passes, 1 if one fails (or the check was interrupted), 2 for bad
input or a port that is missing or busy.
"""
from __future__ import annotations

import argparse
import queue
import statistics
import sys
import time
from pathlib import Path
from typing import Callable, TextIO

import serial

from hipwalk_control.core import cli
from hipwalk_control.core import safety
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import Config, ConfigError
from hipwalk_control.ros.config_location import config_dir, config_file
from hipwalk_driver.core import codec
from hipwalk_driver.core import rig_check as rc
from hipwalk_driver.core.calibration import (DRIVER_FILE, SENSORS, DriverConfig, check_link_setup,
                                             load_driver_config_files)
from hipwalk_driver.core.link import Sample, SerialLink
from hipwalk_driver.core.serial_io import open_serial
from hipwalk_driver.tools.port_access import Refused, open_exclusive

PROG = "rig_check"
#: Frames averaged for a piston position before and after a direction test.
POSITION_FRAMES = 10


class StreamLost(Exception):
    """No frame within the wall-clock bound (the reason, for the table)."""


class RigRun:
    """The sequence over one link; :meth:`run` returns the table's lines.

    Parameters
    ----------
    link : SerialLink
        Started by the caller; its ``on_sample`` puts every sample on ``samples``.
    samples : queue.Queue
        The link's samples, in order.
    config, driver, limits
        The configuration (rate, valve centre, sensor ranges), the driver's
        (calibration, watchdog), the check's limits.
    """

    def __init__(self, link: SerialLink, samples: "queue.Queue[Sample]", config: Config,
                 driver: DriverConfig, limits: rc.RigCheckLimits) -> None:
        self.link = link
        self.samples = samples
        self.config = config
        self.driver = driver
        self.limits = limits
        self.n_legs = link.n_legs
        self.period_us = link.period_us
        self.centre_a = config.actuator.valve_current_center_a
        self.lines: list[rc.Line] = []
        self._piston_noise_m = [0.0] * self.n_legs

    # --- frames -------------------------------------------------------------------------
    def next(self, timeout_s: float | None = None) -> Sample:
        """The next sample (wall clock bound: ``frame_timeout_s``)."""
        try:
            return self.samples.get(timeout=timeout_s or self.limits.frame_timeout_s)
        except queue.Empty:
            raise StreamLost(f"no frame for {timeout_s or self.limits.frame_timeout_s:g} s "
                             f"(wall clock)") from None

    def newest(self) -> list[Sample]:
        """The next sample and every one already waiting, in order: a command that
        answers the last of them answers the newest frame the host has (what the
        Arduino's reaction is timed from must not include the host's lag)."""
        taken = [self.next()]
        while True:
            try:
                taken.append(self.samples.get_nowait())
            except queue.Empty:
                return taken

    # Every command answers the newest frame only (:meth:`newest`): a host that lags
    # behind the stream must not send a burst of commands for old frames (the
    # Arduino would handle several a period, and time its reactions from them).
    def safe(self) -> list[Sample]:
        """The waiting samples (at least one), answered with every valve safe
        (enable bits cleared)."""
        samples = self.newest()
        self.link.disable()
        return samples

    def centred(self, fresh: bool = True) -> list[Sample]:
        """The waiting samples (at least one), answered with every leg enabled at its
        centre current (no flow); ``fresh`` False: stale set-points."""
        samples = self.newest()
        for leg in range(self.n_legs):
            self.link.command(leg, self.centre_a, True, samples[-1].sequence, fresh=fresh)
        return samples

    def _collect(self, step: Callable[[], list[Sample]], frames: int) -> list[Sample]:
        """Samples of ``step`` until there are at least ``frames``."""
        samples: list[Sample] = []
        while len(samples) < frames:
            samples += step()
        return samples

    # --- the sequence -------------------------------------------------------------------
    def plan(self) -> list[tuple[str, Callable[[], None], list[str]]]:
        """The checks in order: (title, check, the table lines it makes)."""
        legs = range(self.n_legs)
        return [("link", self.check_link, ["link"]),
                ("at rest", self.check_rest,
                 [f"sensor leg{leg} {name}" for leg in legs for name in SENSORS]
                 + ["sample rate", "sample jitter", "frames lost"]),
                ("watchdog", self.check_watchdog, [f"watchdog leg{leg}" for leg in legs]),
                ("e-stop latch", self.check_estop, [f"e-stop latch leg{leg}" for leg in legs]),
                ("valve direction", self.check_valves,
                 [f"valve direction leg{leg}" for leg in legs])]

    def run(self, out: TextIO = sys.stdout) -> list[rc.Line]:
        """Every check in order, each announced on ``out`` as it starts
        (``rig_check: checking TITLE``); after a lost stream the rest are 'not run' (FAIL)."""
        lost = ""
        for title, check, names in self.plan():
            if lost:
                self.lines += [rc.not_run(name, "-", lost) for name in names]
                continue
            print(f"{PROG}: checking {title}", file=out, flush=True)
            done = len(self.lines)
            try:
                check()
            except StreamLost as exc:
                lost = str(exc)
                got = {line.check for line in self.lines[done:]}
                self.lines += [rc.not_run(name, "-", lost) for name in names if name not in got]
            finally:
                self.link.disable()
        return self.lines

    def check_link(self) -> None:
        limit = f"configured frames within {self.limits.connect_timeout_s:g} s (wall clock)"
        deadline = time.monotonic() + self.limits.connect_timeout_s
        frames = 0
        while True:
            left = deadline - time.monotonic()
            try:
                sample = self.next(max(0.01, left)) if left > 0 else None
            except StreamLost:
                sample = None
            if sample is None:
                break
            self.link.disable()
            frames += 1
            if sample.frame.status & codec.STATUS_CONFIGURED:
                # (a few more: the configuration's own transition out of the way)
                for _ in range(3):
                    self.safe()
                self.lines.append(rc.Line("link", f"configured after {frames} frame(s)", limit,
                                          True))
                return
        counters = self.link.snapshot().counters
        if frames:
            why = f"{frames} frame(s), never configured ({counters.configs_sent} configuration(s) sent)"
        elif counters.wrong_frames:
            why = f"frames for another leg count ({self.link.snapshot().last_error}): --legs?"
        elif counters.crc_failures or counters.framing_errors:
            why = (f"no valid frame: {counters.crc_failures} CRC failure(s), "
                   f"{counters.framing_errors} framing error(s) (baud rate?)")
        else:
            why = "no frame"
        self.lines.append(rc.Line("link", why, limit, False))
        raise StreamLost(f"no configured stream ({why})")

    def check_rest(self) -> None:
        samples = self._collect(self.safe, self.limits.rest_frames)
        frames = [s.frame for s in samples]
        ranges = safety.sample_limits(self.config).ranges
        ranges_si = [ranges[name] for name in safety.SENSOR_FIELDS]
        for leg in range(self.n_legs):
            self.lines += rc.judge_sensors(frames, leg, self.driver.calibration[leg], ranges_si,
                                           self.driver.adc_bits, self.limits)
            self._piston_noise_m[leg] = statistics.pstdev(s.legs[leg][2] for s in samples)
        self.lines += rc.judge_stream(frames, self.period_us, self.limits)

    def check_watchdog(self) -> None:
        # Leg by leg: one command frame per period, so the frame that echoes it (cmd_seq)
        # marks that leg's last command (a second leg's frame can reach the Arduino a
        # period later than the first's, and cmd_seq does not say which leg it was).
        for leg in range(self.n_legs):
            for _ in range(self.limits.enable_frames):
                self.link.command(leg, self.centre_a, True, self.newest()[-1].sequence)
            last = self.newest()[-1]
            self.link.command(leg, self.centre_a, True, last.sequence)
            # Silence: no command of any kind from here on, until the leg is safe (and
            # one frame more: the judgment bounds the safe state by the next frame).
            frames = [last.frame]
            wait_us = self.limits.watchdog_wait_ms * 1e3
            while True:
                sample = self.next()
                frames.append(sample.frame)
                if sample.frame.watchdog_mask & 1 << leg:
                    frames.append(self.next().frame)
                    break
                if ((sample.frame.t_us - last.frame.t_us) & 0xFFFFFFFF > wait_us
                        or len(frames) > self._frames_for(wait_us)):  # (a clock that stopped)
                    break
            self.link.disable()
            self.lines.append(rc.judge_watchdog(frames, leg, last.frame.seq,
                                                self.driver.watchdog_ms, self.period_us,
                                                self.limits.watchdog_slack_ms))
            self._settle(self.limits.enable_frames)

    def check_estop(self) -> None:
        enabled = [s.frame for s in self._collect(self.centred, self.limits.enable_frames)]
        waiting = self.newest()
        enabled += [s.frame for s in waiting[:-1]]
        stop = waiting[-1]
        self.link.disable()  # the e-stop: every enable bit cleared (as driver_node's ~/estop)
        held = [stop.frame]
        for k in range(2 * self.limits.estop_hold_frames):
            # Stale set-points every other frame, each followed by a frame that answers
            # plainly (a host-lockstep Arduino would otherwise wait for a fresh one).
            held += [s.frame for s in (self.centred(fresh=False) if k % 2 == 0 else self.safe())]
        waiting = self.newest()
        held += [s.frame for s in waiting[:-1]]
        reset = waiting[-1]
        for leg in range(self.n_legs):  # the reset: a fresh command
            self.link.command(leg, self.centre_a, True, reset.sequence)
        released = [reset.frame] + [s.frame for _ in range(3) for s in self.centred()]
        self.link.disable()
        record = rc.EstopRecord(tuple(enabled), stop.frame.seq, tuple(held), reset.frame.seq,
                                tuple(released))
        for leg in range(self.n_legs):
            self.lines.append(rc.judge_estop(record, leg, self.limits))
        self._settle(self.limits.enable_frames)

    def check_valves(self) -> None:
        stroke_m = self.config.actuator.stroke_m
        margin_m = self.limits.valve_end_margin_m
        for leg in range(self.n_legs):
            runs = []
            for sign in (+1, -1):
                start_m = self._position(leg, self._settle(self.limits.settle_frames))
                first_us = None
                stopped = "time"
                driven_s = 0.0
                current_a = self.centre_a + sign * self.limits.valve_step_a
                frames = 0
                while True:
                    waiting = self.newest()
                    sample = waiting[-1]
                    frames += len(waiting)
                    x_m = sample.legs[leg][2]
                    if first_us is None:
                        first_us = sample.frame.t_us
                    driven_s = ((sample.frame.t_us - first_us) & 0xFFFFFFFF) * 1e-6
                    if abs(x_m - start_m) >= self.limits.valve_travel_m:
                        stopped = "travel"
                    elif not margin_m < x_m < stroke_m - margin_m:
                        stopped = "end of stroke"
                    elif (driven_s >= self.limits.valve_time_max_s
                          or frames > self._frames_for(self.limits.valve_time_max_s * 1e6)):
                        stopped = "time"
                    else:
                        self.link.command(leg, current_a, True, sample.sequence)
                        continue
                    self.link.disable()
                    break
                end_m = self._position(leg, self._settle(self.limits.settle_frames))
                runs.append(rc.ValveRun(sign, start_m, end_m, driven_s, stopped))
            self.lines.append(rc.judge_valve(runs, leg, self._piston_noise_m[leg], self.limits))

    def _frames_for(self, arduino_us: float) -> int:
        """Twice the frames that ``arduino_us`` of the Arduino's clock should bring: a
        bound in frames beside each bound in its time, should its clock stop."""
        return 2 * int(arduino_us / self.period_us) + 2

    def _settle(self, frames: int) -> list[Sample]:
        """``frames`` samples with every valve safe (at least :data:`POSITION_FRAMES`)."""
        return self._collect(self.safe, max(frames, POSITION_FRAMES))

    @staticmethod
    def _position(leg: int, samples: list[Sample]) -> float:
        return statistics.fmean(s.legs[leg][2] for s in samples[-POSITION_FRAMES:])


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = cli.ArgumentParser(
        prog=PROG, description="Check a calibrated rig over the serial link (the driver must "
                               "not run): sensors, stream, watchdog, e-stop latch, valve "
                               "directions; a pass/fail table, exit 0 only if all pass.")
    parser.add_argument("--port", help="serial device of the Arduino (default: driver.port)")
    parser.add_argument("--legs", type=int, choices=(1, 2), default=1,
                        help="legs the Arduino serves (default 1)")
    parser.add_argument("--params-file", action="append", default=[], metavar="FILE",
                        help="parameter file in driver.yaml's layout (the calibration; may "
                             "also hold control, actuator, sensors and rig_check sections); "
                             "repeatable, later files win")
    return parser.parse_args(argv)


def setup(options: argparse.Namespace) -> tuple[Config, DriverConfig, rc.RigCheckLimits, int]:
    """The configuration of the run; :class:`Refused` with one line if it is bad."""
    for path in options.params_file:
        if not Path(path).is_file():
            raise Refused(f"--params-file {path}: no such file")
    try:
        config = load_config(config_dir(), extra_files=options.params_file)
        overrides = {"port": options.port} if options.port else None
        driver = load_driver_config_files(config_file(DRIVER_FILE), options.params_file,
                                          overrides)
        limits = rc.load_limits(config_file(rc.LIMITS_FILE), options.params_file,
                                schema_dir=config_dir())
        period_us = check_link_setup(driver, options.legs, config.control.rate_hz,
                                     config.actuator.valve_current_center_a)
    except (ConfigError, ValueError) as exc:
        raise Refused(f"invalid configuration: {exc}") from None
    return config, driver, limits, period_us


def main(argv: list[str] | None = None) -> int:
    try:
        options = parse_args(sys.argv[1:] if argv is None else argv)
        config, driver, limits, period_us = setup(options)
        port = open_exclusive(driver.port, driver.baud)
    except Refused as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    opened = [port]

    def factory(name: str, baud: int) -> serial.Serial:
        # The port opened above first (its errors were refused there), then as the driver.
        if opened:
            return opened.pop()
        return open_serial(name, baud)

    samples: "queue.Queue[Sample]" = queue.Queue()
    link = SerialLink(driver, options.legs, period_us,
                      [config.actuator.valve_current_center_a] * options.legs, samples.put,
                      serial_factory=factory)
    # SIGTERM as Ctrl-C: either way the valves go safe before the port closes.
    cli.interrupt_on_stop_signals()
    run = RigRun(link, samples, config, driver, limits)
    interrupted = False
    print(f"{PROG}: {driver.port}, {options.legs} leg(s), watchdog {driver.watchdog_ms} ms, "
          f"{config.control.rate_hz:g} Hz; the leg must hang free, the supply on", flush=True)
    try:
        link.start()
        lines = run.run()
    except KeyboardInterrupt:
        interrupted = True
        lines = run.lines
    finally:
        link.stop()  # every valve safe (enable bits cleared), then the port closed
    print(rc.format_table(lines), flush=True)
    if interrupted:
        print(f"{PROG}: interrupted; every valve was sent to its safe state", file=sys.stderr)
        return 1
    failed = [line.check for line in lines if not line.passed]
    print(f"{PROG}: {'PASS' if not failed else 'FAIL'}: {len(lines) - len(failed)} of "
          f"{len(lines)} checks passed" + (f" (failed: {', '.join(failed)})" if failed else ""),
          flush=True)
    return 0 if not failed else 1


if __name__ == "__main__":
    raise SystemExit(main())
