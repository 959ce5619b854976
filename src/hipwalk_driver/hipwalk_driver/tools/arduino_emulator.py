"""``arduino_emulator``: the Arduino emulator on a pty, from the command line.

The emulator itself is :class:`hipwalk_driver.core.emulator.ArduinoEmulator`
(the firmware's behaviour, backed by the plant; see that module). This
program opens its pty (``--link`` follows it across an unplug), switches its
faults and rig actions by datagrams on ``--control``, writes the valves'
safe-state events to ``--events`` (JSON lines) and prints a summary when it
stops (Ctrl-C, SIGTERM or ``quit``)::

    arduino_emulator --link /tmp/hipwalk_arduino &
    bringup --hardware --port /tmp/hipwalk_arduino
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import sys
from pathlib import Path

from hipwalk_control.core import cli
from hipwalk_control.core.config import load_config
from hipwalk_control.ros.config_location import config_dir, config_file
from hipwalk_control.core.params import ConfigError
from hipwalk_driver.core.calibration import DRIVER_FILE, load_driver_config
from hipwalk_driver.core.emulator import ArduinoEmulator


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = cli.ArgumentParser(
        prog="arduino_emulator",
        description="Emulate the hipwalk Arduino on a pseudo-terminal, backed by the plant.")
    parser.add_argument("--legs", type=int, default=1, choices=(1, 2), help="legs (default 1)")
    parser.add_argument("--link", help="symlink to the pty, kept across unplug (e.g. /tmp/hipwalk_arduino)")
    parser.add_argument("--events", help="write valve safe-state events (JSON lines) to this file")
    parser.add_argument("--control", help="Unix datagram socket for fault commands "
                                          "(corrupt P | drop P | stall S | unplug S [reset] | clear | quit), "
                                          "rig actions (supply on|off | piston L "
                                          "retracted|extended|free | knee L stop|ANGLE|free | "
                                          "gauge L C PA|off) and rig faults (sensor LEG NAME COUNTS | "
                                          "slow N | jitter US | watchdog late MS | watchdog never | "
                                          "reversed LEG | estop unlatched)")
    parser.add_argument("--driver-config", help="driver.yaml to take the calibration from "
                                                "(default: the installed one)")
    parser.add_argument("--start-us", type=int, default=0,
                        help="clock value at the first sample (e.g. 4294000000 to cross the 2^32 wrap)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fault draws")
    parser.add_argument("--corrupt", type=float, default=0.0, help="start with this corruption probability")
    parser.add_argument("--drop", type=float, default=0.0, help="start with this drop probability")
    parser.add_argument("--host-lockstep", type=float, default=0.0, metavar="S",
                        help="host lockstep: once the host speaks, hold each period that sent a "
                             "sensor frame until the host's command answering it is on the pty, "
                             "at most S seconds of wall clock (e.g. 0.03, well below the driver's "
                             "100 ms stall timeout); the emulator's clock (the plant's) never runs "
                             "ahead of the "
                             "wall clock, and stall/unplug durations count on it (default 0: the "
                             "wall clock, as the Arduino)")
    parser.add_argument("--priority", type=int, default=0, metavar="NICE",
                        help="lower this process's nice value by NICE (e.g. 10) when permitted: "
                             "the emulator stands in for a separate microcontroller, so the "
                             "host's load should not starve it (default 0: unchanged)")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    options = parse_args(sys.argv[1:] if argv is None else argv)
    if options.priority:
        try:
            os.nice(-abs(options.priority))
        except OSError as exc:  # not permitted (no CAP_SYS_NICE): run at normal priority
            print(f"arduino_emulator: cannot raise the priority ({exc}); running at normal "
                  f"priority", file=sys.stderr, flush=True)
    events = open(options.events, "a", encoding="utf-8") if options.events else None

    def write(record: dict) -> None:
        if events is not None:
            events.write(json.dumps(record) + "\n")
            events.flush()

    try:
        driver = load_driver_config(config_file(DRIVER_FILE, options.driver_config),
                                    schema_dir=config_dir())
        emulator = ArduinoEmulator(load_config(config_dir()), driver,
                                   n_legs=options.legs, link=options.link,
                                   start_us=options.start_us, seed=options.seed,
                                   on_event=lambda event: write(event.as_dict()), on_record=write,
                                   host_lockstep_s=options.host_lockstep)
        emulator.faults.set_faults(corrupt=options.corrupt, drop=options.drop)
    except (ConfigError, ValueError) as exc:
        print(f"arduino_emulator: {exc}", file=sys.stderr)
        return 2
    control = None
    if options.control:
        Path(options.control).unlink(missing_ok=True)
        control = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        control.bind(options.control)
        control.setblocking(False)

    def poll() -> None:
        if control is None:
            return
        while True:
            try:
                data = control.recv(256)
            except BlockingIOError:
                return
            answer = emulator.control(data.decode("utf-8", errors="replace"))
            if answer != "ok":
                print(f"arduino_emulator: {answer}", file=sys.stderr, flush=True)

    def interrupt(signum, frame):  # noqa: ARG001
        emulator.request_stop()

    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    device = emulator.open_port()
    timing = (f"host lockstep (hold <= {emulator.host_lockstep_s:g} s)" if emulator.host_lockstep_s
              else "wall clock")
    print(f"arduino_emulator: pty {device}"
          f"{f' (link {emulator.link})' if emulator.link else ''}, {emulator.n_legs} leg(s) at "
          f"{1e6 / emulator.period_us:g} Hz, {timing}; Ctrl-C to stop", flush=True)
    try:
        emulator.run(poll)
    finally:
        emulator.close_port()
        if control is not None:
            control.close()
            Path(options.control).unlink(missing_ok=True)
        c, plant = emulator.counters, emulator.rig.counters
        print(f"arduino_emulator: stopped after {c.ticks} samples: {c.frames_sent} frames sent, "
              f"{c.frames_dropped} dropped, {c.frames_corrupted} corrupted, {c.frames_stalled} "
              f"not sent (stall/unplug), {c.tx_overflow} lost (host not reading); "
              f"{c.commands} commands, {c.configs} configurations, {c.rx_errors} refused; "
              f"{plant.end_stops} end-stop impact(s), {plant.plant_failures} plant failure(s), "
              f"{c.errors} error(s); host lockstep: {c.host_waits} periods held for the host's "
              f"answer, {c.host_missed} not answered in time, host gone {c.host_gone} time(s)",
              flush=True)
        if events is not None:
            events.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
