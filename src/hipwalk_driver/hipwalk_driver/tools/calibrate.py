"""calibrate: measure the rig's calibration, step by step, on the Arduino's serial link.

A guided terminal tool (no ROS). It opens the Arduino's port itself
(:class:`hipwalk_driver.core.link.SerialLink`, exclusively: the driver node must
not run at the same time, and a busy port is refused), shows the live raw
ADC counts of the leg being calibrated, and per leg slot walks through:

1. ``ambient``: supply off, chambers vented: both pressure sensors at
   ambient (``actuator.ambient_pressure_pa``, or the barometer's reading
   typed in);
2. ``piston_retracted`` / ``piston_extended``: the piston held on each end
   stop (0 and ``actuator.stroke_m``);
3. ``knee_stop`` / ``knee_angle``: the knee on its stop
   (``robot.knee_stop_angle_rad``), then at another angle, measured and
   typed in (deg or rad);
4. ``gauge_1`` / ``gauge_2``: a regulated source with a gauge on each
   chamber, its absolute reading typed in (bar or Pa): each pressure
   sensor's gain from that and ambient;
5. ``valve``: supply on, leg free: the valve's centre, the middle of the
   band of DAC counts in which both chamber pressures hold steady
   (:func:`hipwalk_driver.core.rig_calibration.find_valve_centre`), put onto
   ``actuator.valve_current_center_a``.

Each step averages ``calibrate.average_s`` of samples after
``calibrate.settle_s`` (src/hipwalk_bringup/config/calibrate.yaml) and
reports the mean and the noise; a saturated count, a span too small or
noise comparable to the span is refused, one line naming the step, exit
code 2. The valve is held in its safe state except during the valve search,
and put back in it at the end, on a refusal and on Ctrl-C.

The result is a ROS parameters file in driver.yaml's layout (``/**:
ros__parameters: driver: calibration: leg<i>: ...``) that ``bringup
--hardware --port PORT --params-file FILE`` takes, with a
``calibration_record`` section beside it (date, port, device, the board's
identity, every step's mean and noise) that no node reads::

    calibrate --port /dev/ttyACM0 --output rig.yaml
    bringup --hardware --port /dev/ttyACM0 --params-file rig.yaml

Every answer is a line: Enter, or the value asked for. With ``--answers
FILE``, or answers piped on stdin, the steps run without a terminal (each
prompt is then one whole line), which is how the end-to-end test drives it
against the emulator (``tests/test_calibrate.py``).
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import re
import sys
import threading
from pathlib import Path
from typing import Callable, TextIO

import numpy as np
import yaml

from hipwalk_control.core import cli
from hipwalk_control.core.config import Schema, load_config
from hipwalk_control.ros.config_location import config_dir, config_file
from hipwalk_control.core.params import Config, ConfigError
from hipwalk_driver.core import calibration as cal
from hipwalk_driver.core import codec
from hipwalk_driver.core import rig_calibration as rc
from hipwalk_driver.tools.calibrate_link import LinkValveProbe, RigLink
from hipwalk_driver.tools.port_access import Refused, open_exclusive

PROG = "calibrate"
#: Indices of the sensors in a leg's counts (frame order, calibration.SENSORS).
P1, P2, PISTON, KNEE = range(4)
#: How often the live line of counts is redrawn (s).
LIVE_PERIOD_S = 0.2
#: Units a typed value may carry, to SI.
PRESSURE_UNITS = {"pa": 1.0, "kpa": 1e3, "bar": 1e5}
ANGLE_UNITS = {"rad": 1.0, "deg": np.pi / 180.0}
IDENTITY_UNKNOWN = "not reported: no identity frame was received"


# --- the terminal -------------------------------------------------------------

class Terminal:
    """Prompts and answers; on a terminal, the live counts redrawn while it waits."""

    def __init__(self, answers: TextIO, out: TextIO, interactive: bool,
                 live: Callable[[], str]) -> None:
        self._answers, self._out, self.interactive, self._live = answers, out, interactive, live

    def say(self, text: str) -> None:
        print(text, file=self._out, flush=True)

    def ask(self, key: str, text: str, live: bool = False) -> str:
        """One answer line (without its newline); Refused at the end of the input."""
        if not self.interactive:
            # Scripted: one whole line per prompt, with the counts at that moment.
            extra = f" | {self._live()}" if live else ""
            self.say(f"[{key}] {text}{extra}")
            line = self._answers.readline()
        else:
            print(f"[{key}] {text}", file=self._out, flush=True)
            stop = threading.Event()
            drawer = None
            if live:
                drawer = threading.Thread(target=self._draw, args=(stop,), daemon=True)
                drawer.start()
            try:
                line = self._answers.readline()
            finally:
                stop.set()
                if drawer is not None:
                    drawer.join()
                    print(file=self._out, flush=True)
        if not line:
            raise Refused(f"{key}: no answer (end of input)")
        return line.rstrip("\r\n")

    def _draw(self, stop: threading.Event) -> None:
        while not stop.wait(LIVE_PERIOD_S):
            print(f"\r  {self._live()}  (Enter) ", end="", file=self._out, flush=True)

    def value(self, key: str, text: str, units: dict[str, float], default: float | None = None
              ) -> float:
        """A typed number with its unit, in SI; a terminal asks again after a bad one."""
        while True:
            answer = self.ask(key, text)
            try:
                return parse_quantity(answer, units, default)
            except ValueError as exc:
                if not self.interactive:
                    raise Refused(f"{key}: {exc}") from None
                self.say(f"  {exc}; again")


def parse_quantity(text: str, units: dict[str, float], default: float | None = None) -> float:
    """``'5.2 bar'`` -> 520000.0 with ``units`` (lower-case name -> factor to SI).

    An empty answer is ``default`` (ValueError if there is none); the unit is
    required (a bare number could be bar or Pa).
    """
    text = text.strip()
    if not text:
        if default is None:
            raise ValueError("a value with its unit is needed")
        return default
    match = re.fullmatch(r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z]+)", text)
    names = ", ".join(units)
    if not match:
        raise ValueError(f"{text!r} is not a number with a unit ({names})")
    unit = match.group(2).lower()
    if unit not in units:
        raise ValueError(f"{text!r}: unit {match.group(2)!r} is not one of {names}")
    return float(match.group(1)) * units[unit]


# --- the steps ----------------------------------------------------------------

@dataclasses.dataclass
class LegResult:
    """What the steps measured for one leg slot."""

    calibration: dict            # driver.yaml's calibration.leg<i> mapping
    record: dict                 # the means, noises and references, for calibration_record


class Steps:
    """The steps of every leg slot (see the module docstring)."""

    def __init__(self, rig: RigLink, terminal: Terminal, config: Config,
                 base: cal.DriverConfig, settings: rc.CalibrationSettings) -> None:
        self.rig, self.term, self.config, self.base, self.settings = (rig, terminal, config,
                                                                      base, settings)
        self.rate_hz = 1.0 / config.control.period_s
        self.leg = 0

    def live(self) -> str:
        frame = self.rig.latest
        if frame is None:
            return "no frame yet"
        p1, p2, x, knee = frame.legs[self.leg]
        return f"leg{self.leg} counts: p1 {p1:4d}  p2 {p2:4d}  piston {x:4d}  knee {knee:4d}"

    def measure(self, key: str, text: str, inputs: dict[str, int]) -> dict[str, rc.Point]:
        """Wait for Enter, settle, average: one :class:`Point` per named input."""
        self.term.ask(key, f"{text} Enter to measure.", live=True)
        settings = self.settings
        self.rig.collect(settings.samples(settings.settle_s, self.rate_hz) if settings.settle_s
                         else 1, key)
        frames = self.rig.collect(settings.samples(settings.average_s, self.rate_hz), key)
        counts = np.array([frame.legs[self.leg] for frame in frames])
        points = {name: rc.measure_point(key, counts[:, index], self.base.adc_bits)
                  for name, index in inputs.items()}
        self.term.say("  " + "; ".join(f"{name} {p.mean_counts:.2f} counts (noise "
                                       f"{p.noise_counts:.2f}, {p.samples} samples)"
                                       for name, p in points.items()))
        return points

    def fit(self, a: rc.Point, value_a: float, b: rc.Point, value_b: float) -> tuple[float, float]:
        return rc.two_point(a, value_a, b, value_b, self.settings.min_span_counts,
                            self.settings.max_noise_fraction)

    def run_leg(self, leg: int) -> LegResult:
        self.leg = leg
        tag = f"leg{leg}"
        act, robot = self.config.actuator, self.config.robot
        self.term.say(f"--- leg slot {leg} (driver.calibration.{tag}) ---")
        ambient = self.measure(f"{tag}.ambient", "Air supply OFF and both chambers vented "
                               "(at ambient pressure).", {"chamber_1": P1, "chamber_2": P2})
        ambient_pa = self.term.value(
            f"{tag}.ambient_pressure",
            f"Ambient absolute pressure: Enter for {act.ambient_pressure_pa:g} Pa "
            f"(actuator.yaml), or the barometer's reading (e.g. 1.013 bar, 101300 Pa).",
            PRESSURE_UNITS, default=act.ambient_pressure_pa)
        retracted = self.measure(f"{tag}.piston_retracted", "Supply still off. Hold the piston "
                                 "fully retracted, on its end stop (x = 0).", {"piston": PISTON})
        extended = self.measure(f"{tag}.piston_extended", "Hold the piston fully extended, on "
                                f"its end stop (x = {act.stroke_m:g} m).", {"piston": PISTON})
        piston = self.fit(retracted["piston"], 0.0, extended["piston"], act.stroke_m)
        stop = self.measure(f"{tag}.knee_stop", "Let go of the piston. Hold the knee straight, "
                            f"on its stop ({robot.knee_stop_angle_rad:g} rad).", {"knee": KNEE})
        bent = self.measure(f"{tag}.knee_angle", "Hold the knee bent at another angle (the "
                            "further from the stop the better) and measure that angle.",
                            {"knee": KNEE})
        angle_rad = self.term.value(
            f"{tag}.knee_angle_value", "The knee angle you measured, flexion negative (e.g. "
            "-40 deg or -0.70 rad).", ANGLE_UNITS)
        if angle_rad > robot.knee_stop_angle_rad:
            raise Refused(f"{tag}.knee_angle_value: {angle_rad:g} rad is beyond the knee stop "
                          f"(robot.knee_stop_angle_rad = {robot.knee_stop_angle_rad:g} rad; "
                          f"flexion is negative)")
        knee = self.fit(stop["knee"], robot.knee_stop_angle_rad, bent["knee"], angle_rad)
        chambers, gauges = {}, {}
        for number, index in ((1, P1), (2, P2)):
            name = f"chamber_{number}"
            point = self.measure(f"{tag}.gauge_{number}", f"Connect the regulated source with "
                                 f"its gauge to chamber {number} and set a pressure well above "
                                 f"ambient (e.g. 5 bar).", {name: index})[name]
            gauge_pa = self.term.value(
                f"{tag}.gauge_{number}_value", "The gauge's reading as an ABSOLUTE pressure "
                "(gauge reading + ambient), e.g. 5.0 bar or 500000 Pa.", PRESSURE_UNITS)
            chambers[name] = self.fit(ambient[name], ambient_pa, point, gauge_pa)
            gauges[name] = (point, gauge_pa)
        self.term.ask(f"{tag}.valve", "Disconnect the gauge, connect both chambers to the "
                      "valve again, let go of the leg and keep clear: the valve will move it. "
                      "Air supply ON. Enter to start the valve search.", live=True)
        valve, centre = self.valve(leg, f"{tag}.valve")
        calibration = {
            "chamber_1_pressure": {"offset_pa": chambers["chamber_1"][0],
                                   "gain_pa_per_count": chambers["chamber_1"][1]},
            "chamber_2_pressure": {"offset_pa": chambers["chamber_2"][0],
                                   "gain_pa_per_count": chambers["chamber_2"][1]},
            "piston_position": {"offset_m": piston[0], "gain_m_per_count": piston[1]},
            "knee_angle": {"offset_rad": knee[0], "gain_rad_per_count": knee[1]},
            "valve": {"offset_counts": valve[0], "gain_counts_per_a": valve[1]},
        }
        record: dict = {"ambient_pressure_pa": ambient_pa, "knee_angle_rad": angle_rad}
        for label, point in (("ambient_chamber_1", ambient["chamber_1"]),
                             ("ambient_chamber_2", ambient["chamber_2"]),
                             ("gauge_chamber_1", gauges["chamber_1"][0]),
                             ("gauge_chamber_2", gauges["chamber_2"][0]),
                             ("piston_retracted", retracted["piston"]),
                             ("piston_extended", extended["piston"]),
                             ("knee_stop", stop["knee"]), ("knee_angle", bent["knee"])):
            record[f"{label}_counts"] = point.mean_counts
            record[f"{label}_noise_counts"] = point.noise_counts
        record["gauge_chamber_1_pa"] = gauges["chamber_1"][1]
        record["gauge_chamber_2_pa"] = gauges["chamber_2"][1]
        record["valve_no_flow_low_edge_counts"] = centre.low_edge_counts
        record["valve_no_flow_high_edge_counts"] = centre.high_edge_counts
        record["valve_centre_counts"] = centre.centre_counts
        return LegResult(calibration, record)

    def valve(self, leg: int, key: str) -> tuple[tuple[float, float], rc.ValveCentre]:
        """The valve search of leg ``leg``; the valve is safe again when it returns or raises."""
        base_valve = self.base.calibration[leg].valve
        centre_a = self.config.actuator.valve_current_center_a
        nominal = base_valve.to_counts(centre_a, self.base.dac_bits)
        search = rc.valve_search(self.settings, self.rate_hz, nominal, base_valve.gain,
                                 self.base.dac_range(leg))
        probe = LinkValveProbe(self.rig, leg, key)
        self.term.say(f"  searching {search.nominal_counts} +- {search.amplitude_counts} DAC "
                      f"counts for the band where both chamber pressures hold steady")
        try:
            probe.enable(nominal)
            centre = rc.find_valve_centre(probe, search, key, progress=lambda t: self.term.say(
                "  " + t))
        finally:
            self.rig.release()  # the valve back in its safe state (enable bit cleared)
        self.term.say(f"  no flow from {centre.low_edge_counts + 1} to "
                      f"{centre.high_edge_counts - 1} counts: centre {centre.centre_counts:.1f} "
                      f"counts ({centre_a:g} A)")
        return rc.valve_from_centre(centre.centre_counts, base_valve.gain, centre_a), centre


# --- the file -----------------------------------------------------------------

def board_identity(port: str, frame: codec.IdentityFrame | None = None) -> dict[str, str]:
    """What is known of the board on ``port``: its device, the firmware's identity frame
    (protocol version, board, legs, build; :mod:`hipwalk_driver.core.identity`) and, for USB,
    its descriptors."""
    from serial.tools import list_ports

    from hipwalk_driver.core.identity import describe

    device = os.path.realpath(port)
    found = {"device": device,
             "board_identity": describe(frame) if frame is not None else IDENTITY_UNKNOWN,
             "usb": "none (not a USB serial device)"}
    for info in list_ports.comports():
        if os.path.realpath(info.device) == device and info.vid is not None:
            found["usb"] = (f"{info.vid:04x}:{info.pid:04x} serial {info.serial_number or '?'} "
                            f"({info.manufacturer or '?'} {info.product or '?'})")
    return found


class _Quoted(str):
    pass


def _dump(document: dict) -> str:
    class Dumper(yaml.SafeDumper):
        pass

    # Every string quoted: rcl and YAML then agree that it is a string (a date is not).
    Dumper.add_representer(_Quoted, lambda d, v: d.represent_scalar(
        "tag:yaml.org,2002:str", str(v), style='"'))
    return yaml.dump(document, Dumper=Dumper, sort_keys=False, default_flow_style=False)


def calibration_document(legs: list[LegResult], port: str, base_file: str,
                         identity: dict[str, str], date: str) -> str:
    """The parameters file's text (see the module docstring)."""
    record: dict = {"date_utc": _Quoted(date), "port": _Quoted(port),
                    "device": _Quoted(identity["device"]),
                    "board_identity": _Quoted(identity["board_identity"]),
                    "usb": _Quoted(identity["usb"]), "base_file": _Quoted(base_file),
                    "legs": len(legs)}
    for index, leg in enumerate(legs):
        record[f"leg{index}"] = leg.record
    document = {"/**": {"ros__parameters": {
        "driver": {"calibration": {f"leg{i}": leg.calibration for i, leg in enumerate(legs)}},
        "calibration_record": record}}}
    header = ("# hipwalk rig calibration, measured by calibrate "
              "(src/hipwalk_driver/hipwalk_driver/tools/calibrate.py).\n"
              f"# bringup --hardware --port {port} --params-file THIS_FILE\n"
              "# driver.calibration replaces driver.yaml's for these leg slots; "
              "calibration_record is read by no node.\n")
    return header + _dump(document)


def checked_config(base_section: dict, legs: list[LegResult], schema: Schema) -> cal.DriverConfig:
    """The driver configuration the file makes of the base one; Refused if it is invalid.

    ``schema`` is :func:`hipwalk_driver.core.calibration.driver_schema` of the
    configuration folder.
    """
    section = dict(base_section)
    calibration = dict(section["calibration"])
    for index, leg in enumerate(legs):
        calibration[f"leg{index}"] = leg.calibration
    section["calibration"] = calibration
    try:
        return cal.driver_config_from_section(section, schema)
    except ConfigError as exc:
        raise Refused(f"the measured calibration is not a valid driver configuration: {exc}") \
            from None


# --- console script -----------------------------------------------------------

def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = cli.ArgumentParser(
        prog=PROG, description="Measure the rig's calibration (driver.yaml's "
        "driver.calibration) step by step on the Arduino's serial port; the driver must not "
        "run meanwhile.")
    parser.add_argument("--port", required=True, help="the Arduino's serial device")
    parser.add_argument("--output", "-o", required=True,
                        help="the parameters file to write (bringup --params-file)")
    parser.add_argument("--force", action="store_true", help="replace an existing --output")
    parser.add_argument("--legs", type=int, default=1, choices=(1, 2),
                        help="leg slots of the Arduino (default 1)")
    parser.add_argument("--driver-config",
                        help="driver.yaml to start from: baud, ADC/DAC bits, command limits "
                             "and the valve's V/I gain (default: the installed one)")
    parser.add_argument("--settings", help="calibrate.yaml (default: the installed one)")
    parser.add_argument("--answers", help="read the answers from this file, one a line, "
                                          "instead of the terminal")
    options = parser.parse_args(argv)
    if os.path.exists(options.output) and not options.force:
        parser.error(f"--output {options.output} exists (--force to replace it)")
    if not os.path.isdir(os.path.dirname(os.path.abspath(options.output))):
        parser.error(f"--output {options.output}: no such folder")
    if options.answers and not os.path.isfile(options.answers):
        parser.error(f"--answers {options.answers}: no such file")
    return options


def run(options: argparse.Namespace, out: TextIO) -> int:
    config = load_config(config_dir())
    base_path = str(config_file(cal.DRIVER_FILE, options.driver_config))
    base_section = cal.load_driver_sections(base_path)
    schema = cal.driver_schema(config_dir())
    base = dataclasses.replace(cal.driver_config_from_section(base_section, schema),
                               port=options.port)
    settings = rc.load_settings(config_file(rc.SETTINGS_FILE, options.settings),
                                schema_dir=config_dir())
    if options.legs > len(base.calibration):
        raise Refused(f"--legs {options.legs}: {base_path} has {len(base.calibration)} leg slot(s)")
    open_exclusive(options.port, base.baud).close()  # missing or busy: refused here
    rig = RigLink(base, options.legs, round(config.control.period_s * 1e6),
                  config.actuator.valve_current_center_a)
    answers = open(options.answers, encoding="utf-8") if options.answers else sys.stdin
    interactive = answers is sys.stdin and sys.stdin.isatty() and out.isatty()
    try:
        rig.start(settings.first_frame_timeout_s)
        steps = Steps(rig, Terminal(answers, out, interactive, lambda: steps.live()), config,
                      base, settings)
        print(f"{PROG}: {options.port}, {options.legs} leg slot(s); the valve stays safe until "
              f"the valve step. Answer each step with Enter (or the value asked for).",
              file=out, flush=True)
        results = [steps.run_leg(leg) for leg in range(options.legs)]
    finally:
        rig.stop()
        if answers is not sys.stdin:
            answers.close()
    checked_config(base_section, results, schema)
    date = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    text = calibration_document(results, options.port, os.path.abspath(base_path),
                                board_identity(options.port, rig.link.identity), date)
    temporary = Path(options.output + ".tmp")
    temporary.write_text(text, encoding="utf-8")
    os.replace(temporary, options.output)  # never a half-written file under the name
    print(f"{PROG}: wrote {options.output}; use it with bringup --hardware --port "
          f"{options.port} --params-file {options.output}", file=out, flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    options = parse_args(sys.argv[1:] if argv is None else argv)
    cli.interrupt_on_stop_signals()  # Ctrl-C or SIGTERM: the valve safe, nothing written
    try:
        return run(options, sys.stdout)
    except (Refused, rc.CalibrationRefused, ConfigError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr, flush=True)
        return 2
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted; the valve is safe, nothing written", file=sys.stderr,
              flush=True)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
