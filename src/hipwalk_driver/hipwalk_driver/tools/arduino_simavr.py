"""``arduino_simavr``: the compiled firmware under simavr on a pty, the plant behind it.

The harness is :class:`hipwalk_driver.core.simavr.SimavrArduino`; this is its
command line (one-line errors, exit code 2).
"""
from __future__ import annotations

import signal
import sys

from hipwalk_control.core import cli
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import ConfigError
from hipwalk_control.ros.config_location import config_dir, config_file
from hipwalk_driver.core.calibration import DRIVER_FILE, load_driver_config
from hipwalk_driver.core.simavr import BOARDS, F_CPU_HZ, SimavrArduino, default_build

def main(argv: list[str] | None = None) -> int:
    parser = cli.ArgumentParser(
        prog="arduino_simavr",
        description="Run the compiled hipwalk firmware under simavr on a pty, with the plant behind it "
                    "(lockstep, the simulated clock paced to the wall clock).")
    parser.add_argument("--board", choices=sorted(BOARDS), default="uno")
    parser.add_argument("--build", help=f"build folder of make -C firmware avr harness "
                                        f"(default {default_build()})")
    parser.add_argument("--link", help="symlink to the pty (e.g. /tmp/hipwalk_avr)")
    parser.add_argument("--seconds", type=float, help="stop after this much simulated time")
    parser.add_argument("--driver-config", help="driver.yaml (default: the installed one)")
    parser.add_argument("--no-realtime", action="store_true", help="run as fast as simavr can")
    parser.add_argument("--host-lockstep", type=float, default=0.0, metavar="S",
                        help="hold each period until the host's command frame is on the pty, at most S "
                             "seconds of wall clock (e.g. 0.05, below the driver's stall timeout): the "
                             "loop closes within one simulated period however loaded the host is "
                             "(default 0: off)")
    options = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        driver = load_driver_config(config_file(DRIVER_FILE, options.driver_config),
                                    schema_dir=config_dir())
        arduino = SimavrArduino(load_config(config_dir()), driver,
                                board=options.board, build=options.build, link=options.link)
    except (ConfigError, ValueError, FileNotFoundError, RuntimeError) as exc:
        print(f"arduino_simavr: {exc}", file=sys.stderr)
        return 2
    arduino.keep_writes = False
    stopping = []
    signal.signal(signal.SIGINT, lambda *_: stopping.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(1))
    print(f"arduino_simavr: {options.board} ({arduino.mcu}, {arduino.n_legs} leg(s)) on pty "
          f"{arduino.harness.pty}{f' (link {arduino.link})' if arduino.link else ''}; Ctrl-C to stop",
          flush=True)
    try:
        arduino.run(options.seconds, realtime=not options.no_realtime, stop=lambda: bool(stopping),
                    host_lockstep_s=options.host_lockstep)
    finally:
        s, c = arduino.harness.state, arduino.counters
        arduino.close()
        print(f"arduino_simavr: stopped after {c.periods} periods ({s.cycle / F_CPU_HZ:.3f} s simulated "
              f"in {c.wall_s:.3f} s): {s.tx_frames} frames sent, {s.rx_bytes} bytes received, "
              f"{c.dac_writes} DAC writes, {c.dropped_bytes} bytes dropped before the host spoke, "
              f"{c.host_waits} periods held for the host's answer ({c.host_missed} not answered in "
              f"time); simulated clock at most {c.behind_s * 1e3:.0f} ms behind "
              f"the wall clock", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
