"""bringup: start the hipwalk graph, watch it, stop it cleanly.

    bringup                                  # one leg, average walk, lockstep, until Ctrl-C
    bringup --gait brisk --duration 10       # stops after 10 s of simulated time, prints metrics
    bringup --legs 2 --timing realtime
    bringup --params-file my.yaml -p trajectory.lambda_per_s:=30

Starts the sim node (standing in for the driver), and per leg a
trajectory_node and a force_node (under /left and /right for two legs, the
right leg tracking -theta1d). Parameters (``--params-file``, ``-p``) are
forwarded to every child. While the run goes on it prints progress; at the
end (duration reached) it prints the tracking metrics of each leg, computed
from the messages it received. Ctrl-C (or SIGTERM) stops every child within
a few seconds; if a child dies, bringup stops the rest and exits non-zero
naming it. DDS discovery stays on this machine unless ``--network`` is given.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time


from hipwalk_bringup.children import ChildGroup, executable
from hipwalk_control.params import GAIT_NAMES, ConfigError, load_config

ROLES = ("trajectory_node", "force_node")
STARTUP_TIMEOUT_S = 60.0


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="bringup", description=__doc__.splitlines()[0])
    parser.add_argument("--legs", type=int, choices=(1, 2), default=1, help="number of legs (default 1)")
    parser.add_argument("--gait", choices=GAIT_NAMES, help="gait (default: gaits.yaml's gait.name)")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="simulated seconds to run, then stop and print metrics (0: until Ctrl-C)")
    parser.add_argument("--timing", choices=("lockstep", "realtime"), default="lockstep",
                        help="sim timing mode (default lockstep)")
    parser.add_argument("--params-file", action="append", default=[],
                        help="ROS parameter file forwarded to every node (repeatable)")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                        help="parameter forwarded to every node (repeatable)")
    parser.add_argument("--settle", type=float, default=2.0, help="metrics ignore the first SETTLE s")
    parser.add_argument("--network", action="store_true",
                        help="let DDS discover peers on the network (default: this machine only)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    options = parser.parse_args(argv)
    if not (math.isfinite(options.duration) and options.duration >= 0.0):
        parser.error("--duration must be >= 0")
    for path in options.params_file:
        if not os.path.isfile(path):
            parser.error(f"--params-file {path}: no such file")
    for item in options.param:
        if ":=" not in item:
            parser.error(f"-p {item}: expected NAME:=VALUE")
    return options


def build_children(options: argparse.Namespace) -> tuple[ChildGroup, list[str]]:
    legs = [""] if options.legs == 1 else ["left", "right"]
    common: list[str] = []
    for path in options.params_file:
        common += ["--params-file", os.path.abspath(path)]
    for item in options.param:
        common += ["-p", item]
    if options.gait:
        common += ["-p", f"gait.name:={options.gait}"]
    group = ChildGroup()
    legs_value = "['" + "','".join(legs) + "']"
    group.add("sim_node", [str(executable("hipwalk_sim", "sim_node")), "--ros-args", *common,
                           "-p", f"legs:={legs_value}", "-p", f"timing_mode:={options.timing}",
                           "-p", f"duration_s:={options.duration}",
                           "-p", "min_sensor_subscribers:=2"])
    for leg in legs:
        for role in ROLES:
            args = [str(executable("hipwalk_control", role)), "--ros-args", *common]
            if leg:
                args += ["-r", f"__ns:=/{leg}"]
            if leg == "right" and role == "trajectory_node":
                args += ["-p", "mirror_gait:=true"]
            if options.timing == "lockstep":
                args += ["-p", "use_sim_time:=true"]  # the sim's /clock is the time
            group.add(f"{leg + '/' if leg else ''}{role}", args)
    return group, legs


def _watch(group: ChildGroup, monitor, options: argparse.Namespace, finished, stop: threading.Event
           ) -> None:
    """Start the children in order, watch them, print progress; set ``finished`` to the exit code."""
    # Controllers first; the sim only once the listener hears them (and the
    # sim waits for both controllers' sensor subscriptions), so that no
    # sample of the run is missed.
    sim, *controllers = group.children
    for child in controllers:
        child.start()
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while not monitor.connected() and not stop.is_set():
        if time.monotonic() > deadline or group.first_exited() is not None:
            break
        time.sleep(0.05)
    if stop.is_set():
        return
    sim.start()
    last_progress = time.monotonic()
    code = 0
    while not stop.wait(0.05):
        exited = group.first_exited()
        if exited is not None:
            if exited.name == "sim_node" and exited.poll() == 0 and options.duration > 0:
                time.sleep(0.5)  # duration reached: let what is in flight arrive
            else:
                print(f"bringup: {exited.name} exited with code {exited.poll()}; stopping the rest",
                      file=sys.stderr, flush=True)
                code = 1
            break
        if not options.quiet and time.monotonic() - last_progress >= 1.0:
            last_progress = time.monotonic()
            print(f"bringup: {monitor.progress(options.duration)}", flush=True)
    finished.set_result(code)


def main(argv: list[str] | None = None) -> int:
    options = parse_args(sys.argv[1:] if argv is None else argv)
    if not options.network:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    try:
        config = load_config(extra_files=options.params_file,
                             overrides={"gait.name": options.gait} if options.gait else None)
        group, legs = build_children(options)
    except (ConfigError, FileNotFoundError) as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return 2

    # SIGTERM ends the run like Ctrl-C.
    def interrupt(signum, frame):  # noqa: ARG001
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)
    signal.signal(signal.SIGINT, interrupt)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.task import Future

    from hipwalk_bringup.monitor import Monitor

    rclpy.init(args=[], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    monitor = Monitor(legs, config.control.period_s)
    executor = SingleThreadedExecutor()
    executor.add_node(monitor)
    print(f"bringup: {len(legs)} leg(s), gait {config.gait.name}, {options.timing}, "
          f"{'until Ctrl-C' if options.duration == 0 else f'{options.duration:g} s'}", flush=True)
    finished = Future()
    stop = threading.Event()
    watcher = threading.Thread(target=_watch, args=(group, monitor, options, finished, stop),
                               daemon=True)
    code = 0
    try:
        watcher.start()
        # The listener spins here (signals reach this thread); the watcher
        # thread starts and watches the children and completes ``finished``.
        executor.spin_until_future_complete(finished)
        code = finished.result() if finished.done() else 0
    except KeyboardInterrupt:
        print("bringup: interrupted, stopping", flush=True)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        stop.set()
        watcher.join(timeout=STARTUP_TIMEOUT_S)
        group.stop_all()
        if code == 0 and options.duration > 0 and finished.done():
            print(monitor.metrics_table(config, options.settle), flush=True)
        executor.shutdown()
        monitor.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
