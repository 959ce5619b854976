"""bringup: start the hipwalk graph, watch it, stop it cleanly.

    bringup                                  # one leg, average walk, lockstep, until Ctrl-C
    bringup --gait brisk --duration 10       # stops after 10 s of simulated time, prints metrics
    bringup --legs 2 --timing realtime
    bringup --params-file my.yaml -p trajectory.lambda_per_s:=30
    bringup --duration 10 --record bags      # also records a bag: bags/<date>_average_1leg
    bringup --hardware --port /dev/ttyACM0   # on the Arduino: the driver instead of the sim
    bringup --controllers separate           # a trajectory_node and a force_node process per leg

Starts the sim node (standing in for the driver; with ``--hardware`` the
driver node on the Arduino's serial port), and per leg the trajectory and
the force controller (under /left and /right for two legs, the right leg
tracking -theta1d): by default every leg's in one ``controllers_node``
process (``--controllers shared``), each leg's trajectory controller
handing the sample and the torque to its force controller by a call
(docs/BENCHMARKS.md: less latency and CPU); ``--controllers combined``
starts one such process per leg, ``--controllers separate`` two per leg,
talking over DDS. The sim or driver and the controllers spin rclpy's
C++ EventsExecutor (``--executor events``, the default; ``single``: its
Python executor). These choices, the priority and the CPUs below reach each
child as its runtime parameters (``--ros-args -p runtime.executor:=...``,
:mod:`hipwalk_control.ros.runtime`). On the wall clock (realtime,
``--hardware``) the sim or driver and the controllers run under SCHED_FIFO
priority N (``--rt-priority N`` or ``control.realtime_priority``, 50 by
default; 0: the normal scheduler), bringup and the recorder at N - 1, where
permitted (root, CAP_SYS_NICE or an rtprio limit; if not, bringup says so
once and the run goes on as with 0), and (``--cpu-pinning auto``, the
default) with a CPU for each, the sim or driver and each controller process
run pinned to a CPU of their own; there (``--cpu-latency auto``, the
default, where permitted) every CPU's wake-up latency is held at 0 us while
the run lasts (under SCHED_FIFO on a kernel without a cpuidle driver, also
by a SCHED_IDLE poller per CPU: ``realtime.poll_idle_cpus``; ``hold``: the
request only), and once every child runs the thread of bringup's monitor
that takes its batches yields to them (SCHED_IDLE, unless under
SCHED_FIFO). Parameters (``--params-file``, ``-p``) are forwarded
to every child. While the run goes on it prints progress; at the
end (duration reached) it prints the tracking metrics of each leg, computed
from the messages it received. On hardware the Arduino's clock is the time
(no ``use_sim_time``; ``--duration`` counts Arduino time from the first
sample), and the driver's exit at the end of the duration ends the run. With
``--ramp S`` (5 s by default on ``--hardware``) the gait's amplitude ramps up
from zero over S seconds at the start, and on Ctrl-C or SIGTERM down to zero
again over S seconds (each trajectory controller's ``ramp_down`` service)
before the e-stop: theta1d and its rate and acceleration stay continuous
(:func:`hipwalk_control.core.gaits.amplitude_ramp`). Ctrl-C (or SIGTERM) stops every
child within a few seconds (after that ramp), and first calls the sim's (or the driver's) latching
``estop`` service, so the valves are in their safe state before anything
stops; if a child dies, bringup does the same, stops the rest and exits
non-zero naming it; if bringup itself dies (even by SIGKILL), every child gets
SIGTERM from the kernel at once and stops as on Ctrl-C, the recorder closing
its bag (:mod:`hipwalk_bringup.ros.children`). The configuration every node will
build (``--params-file``, ``-p``) is checked before any starts: a bad file or
value is one line and exit code 2. DDS discovery stays on this machine unless ``--network`` is given.
With ``--record DIR`` the recorder (:mod:`hipwalk_bringup.ros.recorder`) is
started first and stopped last, so the bag holds every message of the run;
an existing or unwritable bag folder is refused before anything starts.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time


from hipwalk_bringup.ros import bag_names, bag_topics
from hipwalk_control.core import cli
from hipwalk_bringup.ros.children import ChildGroup
from hipwalk_driver.ros.bringup_support import driver_command, legs_parameter
from hipwalk_control.ros import runtime
from hipwalk_control.ros.install_paths import executable
from hipwalk_control.ros.dds import choose_dds_transport, use_recording_profile
from hipwalk_control.core.config import load_config
from hipwalk_control.ros.config_location import config_dir
from hipwalk_control.core.params import GAIT_NAMES, MAX_RAMP_S, ConfigError
from hipwalk_control.core.rcl_values import parameter_overrides

ROLES = ("trajectory_node", "force_node")
#: --controllers: one process for every leg, one per leg, two per leg.
CONTROLLER_LAYOUTS = ("shared", "combined", "separate")
#: The legs that track -theta1d (two legs: the right one walks in antiphase).
MIRRORED_LEGS = ("right",)
STARTUP_TIMEOUT_S = 60.0
#: --ramp's default on the rig: the gait's amplitude comes up (and, on Ctrl-C, down) over this, s.
HARDWARE_RAMP_S = 5.0
#: After a ramp down, the gait held at zero this long (samples' clock) before the e-stop, s.
RAMP_REST_S = 0.1
#: At the end of a run, the longest wait for the last sample's messages, s.
END_WAIT_S = 30.0
#: How long bringup waits for the e-stop service to answer before stopping the children anyway.
ESTOP_TIMEOUT_S = 2.0
#: An unanswered e-stop request is sent again after this long, s (a new client's
#: first response can be dropped: services.call_until_answered); it latches, so
#: twice is once.
ESTOP_RESEND_S = 0.5
# The recorder writes what it still holds before it exits; give it time.
RECORDER_STOP_TIMEOUT_S = 60.0


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = cli.ArgumentParser(prog="bringup", description=__doc__.splitlines()[0])
    parser.add_argument("--legs", type=int, choices=(1, 2), default=1, help="number of legs (default 1)")
    parser.add_argument("--gait", choices=GAIT_NAMES, help="gait (default: gaits.yaml's gait.name)")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="simulated seconds to run, then stop and print metrics (0: until Ctrl-C)")
    parser.add_argument("--timing", choices=("lockstep", "realtime"),
                        help="sim timing mode (default lockstep; not with --hardware)")
    parser.add_argument("--controllers", choices=CONTROLLER_LAYOUTS, default="shared",
                        help="shared (default): one controllers_node process for every leg; "
                             "combined: one per leg; separate: trajectory_node and force_node "
                             "as two processes per leg (one leg: shared and combined are the same)")
    parser.add_argument("--hardware", action="store_true",
                        help="run on the Arduino: start the driver node on --port instead of the sim")
    parser.add_argument("--port", help="with --hardware: the Arduino's serial device "
                        "(or the arduino_emulator's --link)")
    parser.add_argument("--params-file", action="append", default=[],
                        help="ROS parameter file forwarded to every node (repeatable)")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                        help="parameter forwarded to every node (repeatable)")
    parser.add_argument("--ramp", type=float, metavar="S",
                        help="the gait's amplitude ramps up from 0 over S seconds at the start, "
                             "and down to 0 over S seconds on Ctrl-C before the e-stop "
                             f"(default {HARDWARE_RAMP_S:g} with --hardware, else gait.ramp_s of "
                             "gaits.yaml: 0)")
    parser.add_argument("--settle", type=float, default=2.0, help="metrics ignore the first SETTLE s")
    parser.add_argument("--network", action="store_true",
                        help="let DDS discover peers on the network (default: this machine only)")
    parser.add_argument("--rt-priority", type=int, metavar="N",
                        help="realtime and --hardware: SCHED_FIFO priority of the sim or driver "
                             "and the controllers, 0 for the normal scheduler (default: "
                             "control.realtime_priority of the configuration)")
    parser.add_argument("--executor", choices=runtime.EXECUTORS, default="events",
                        help="the executor the sim or driver and the controllers spin in: "
                             "events (default: rclpy's C++ EventsExecutor, less than half the "
                             "CPU per period) or single (its Python SingleThreadedExecutor)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument("--cpu-pinning", choices=("auto", "off"), default="auto",
                        help="on the wall clock: the sim (or the driver) and each controller "
                             "process on a CPU of its own, when there is one for each (auto, "
                             "the default), or every process on every CPU (off)")
    parser.add_argument("--cpu-latency", choices=("auto", "hold", "off"), default="auto",
                        help="on the wall clock: hold every CPU's wake-up latency at 0 us while "
                             "the run lasts (/dev/cpu_dma_latency, where permitted: idle CPUs "
                             "then poll instead of sleeping) and, under SCHED_FIFO on a kernel "
                             "without a cpuidle driver, which cannot honour that, keep each CPU "
                             "busy with a SCHED_IDLE poller (auto, the default); only the "
                             "request (hold); or leave the CPUs' idle states to the system (off)")
    parser.add_argument("--record", metavar="DIR",
                        help="record a bag of the run in DIR (see the record command)")
    parser.add_argument("--bag-name", help="with --record: the bag's folder name "
                        "(default <date>_<gait>_<legs>leg)")
    parser.add_argument("--record-topic", action="append", default=[], metavar="TOPIC",
                        help="with --record: record only this topic (repeatable)")
    options = parser.parse_args(argv)
    if not (math.isfinite(options.duration) and options.duration >= 0.0):
        parser.error("--duration must be >= 0")
    if not (math.isfinite(options.settle) and options.settle >= 0.0):
        parser.error("--settle must be >= 0")  # as report refuses it
    if options.ramp is not None and not (math.isfinite(options.ramp)
                                         and 0.0 <= options.ramp <= MAX_RAMP_S):
        parser.error(f"--ramp must be 0..{MAX_RAMP_S:g} s")
    if options.rt_priority is not None and not 0 <= options.rt_priority <= 99:
        parser.error("--rt-priority must be 0..99")
    for path in options.params_file:
        if not os.path.isfile(path):
            parser.error(f"--params-file {path}: no such file")
    for item in options.param:
        if ":=" not in item:
            parser.error(f"-p {item}: expected NAME:=VALUE")
    if (options.bag_name or options.record_topic) and not options.record:
        parser.error("--bag-name and --record-topic need --record DIR")
    if options.hardware:
        if options.timing:
            parser.error("--timing is the sim's; on --hardware the Arduino's clock is the time")
        if not options.port:
            parser.error("--hardware needs --port DEVICE (the Arduino's serial port)")
        if not os.path.exists(options.port):
            parser.error(f"--port {options.port}: no such device (is the Arduino plugged in?)")
        options.timing = "hardware"  # what the recorder notes and the monitor's time axis follows
        if options.ramp is None and not any(item.split(":=", 1)[0].strip() == "gait.ramp_s"
                                            for item in options.param):
            options.ramp = HARDWARE_RAMP_S  # a gentle first motion on the rig
    elif options.port:
        parser.error("--port needs --hardware")
    else:
        options.timing = options.timing or "lockstep"
    return options


def recorded_topics(options: argparse.Namespace) -> list[bag_topics.TopicSpec]:
    """The hipwalk topics the recorder of ``--record`` subscribes."""
    from hipwalk_bringup.ros.recorder import topic_table

    per_leg, shared = topic_table()
    all_topics = bag_topics.graph_topics(bag_topics.leg_names(options.legs), per_leg, shared)
    return bag_topics.select_topics(all_topics, options.record_topic)[0]


def build_recorder(options: argparse.Namespace, bag_path: str, gait: str) -> ChildGroup:
    """The recorder child of ``--record`` (a group of its own: it is stopped last)."""
    args = [str(executable("hipwalk_bringup", "record")), os.path.dirname(bag_path),
            "--name", os.path.basename(bag_path), "--legs", str(options.legs), "--gait", gait,
            "--timing", options.timing]
    for path in options.params_file:
        args += ["--params-file", os.path.abspath(path)]
    for item in options.param:
        args += ["-p", item]
    for topic in options.record_topic:
        args += ["--topic", topic]
    if options.network:
        args.append("--network")
    group = ChildGroup()
    group.add("recorder", args)
    return group


def _recorder_ready(monitor, topics: list[bag_topics.TopicSpec]) -> bool:
    """The graph shows the recorder's subscription on every topic it records."""
    return all(any(info.node_name == "recorder"
                   for info in monitor.get_subscriptions_info_by_topic(spec.name))
               for spec in topics)


def build_children(options: argparse.Namespace) -> tuple[ChildGroup, list[str]]:
    legs = bag_topics.leg_names(options.legs)
    common: list[str] = []
    for path in options.params_file:
        common += ["--params-file", os.path.abspath(path)]
    for item in options.param:
        common += ["-p", item]
    if options.gait:
        common += ["-p", f"gait.name:={options.gait}"]
    if options.ramp is not None:
        common += ["-p", f"gait.ramp_s:={float(options.ramp)}"]
    # rclpy's C++ EventsExecutor by default (less than half the CPU per period, and
    # lockstep 1.3-1.4 sim-s per wall-s instead of 0.76-0.83; spin.make_executor).
    common += runtime.ros_args(executor=options.executor)
    group = ChildGroup()
    if options.hardware:
        # The Arduino streams from its reset on; bringup starts the driver
        # only once the controllers (and the recorder) listen.
        group.add("driver_node", driver_command(options.port, legs, common, options.duration))
    else:
        # With a recorder on every hip/sensors, the sim also waits for it (it subscribes those last).
        # hip/sensors subscribers per leg: trajectory_node and force_node, or the
        # one subscription of controllers_node (the leg's trajectory node).
        sensor_subscribers = 2 if options.controllers == "separate" else 1
        if options.record:
            recorded = {spec.leg for spec in recorded_topics(options) if spec.role == "sensors"}
            if recorded.issuperset(legs):
                sensor_subscribers += 1
        group.add("sim_node", [str(executable("hipwalk_sim", "sim_node")), "--ros-args", *common,
                               "-p", f"legs:={legs_parameter(legs)}",
                               "-p", f"timing_mode:={options.timing}",
                               "-p", f"duration_s:={options.duration}",
                               "-p", f"min_sensor_subscribers:={sensor_subscribers}"])
    # The sim's /clock is the time in lockstep.
    clock = ["-p", "use_sim_time:=true"] if options.timing == "lockstep" else []
    if options.controllers == "shared" and len(legs) > 1:
        group.add("controllers_node", [
            str(executable("hipwalk_control", "controllers_node")), "--legs", *legs,
            "--mirrored", *MIRRORED_LEGS, "--ros-args", *common, *clock])
        return group, legs
    roles = ROLES if options.controllers == "separate" else ("controllers_node",)
    for leg in legs:
        for role in roles:
            args = [str(executable("hipwalk_control", role)), "--ros-args", *common]
            if leg:
                args += ["-r", f"__ns:=/{leg}"]
            if leg in MIRRORED_LEGS and role != "force_node":
                args += ["-p", "mirror_gait:=true"]
            group.add(f"{leg + '/' if leg else ''}{role}", args + clock)
    return group, legs


def cpu_plan(children: list[str], cpus: list[int]) -> dict[str, int]:
    """The CPU of each child (its ``runtime.cpus``): each on a CPU of its own, the first
    (the sim or the driver) on ``cpus[0]``; nothing unless there is a CPU for every child.

    Two controller processes sharing a core answered later than unpinned ones
    (two legs on two cores, docs/BENCHMARKS.md). Bringup and the recorder are
    not pinned: they take what the loop leaves.
    """
    if len(children) > len(cpus):
        return {}
    return dict(zip(children, cpus))


def _watch(group: ChildGroup, monitor, options: argparse.Namespace, finished, stop: threading.Event,
           recorder: ChildGroup | None = None, recorded: list[bag_topics.TopicSpec] | None = None,
           yield_cpu: bool = False) -> None:
    """Start the children in order, watch them, print progress; set ``finished`` to the exit code.

    With ``yield_cpu``, once every child runs, the monitor's batch thread goes
    under SCHED_IDLE (:meth:`hipwalk_bringup.ros.monitor.Monitor.yield_cpu`).
    """
    # Recorder and controllers first; the sim (or the driver) only once the
    # listener hears them and the recorder listens (and the sim waits for the
    # controllers' and the recorder's sensor subscriptions), so that no sample
    # of the run is missed.
    source, *controllers = group.children
    if recorder is not None:
        recorder.start_all()
    for child in controllers:
        child.start()

    def first_exited():
        return group.first_exited() or (recorder.first_exited() if recorder else None)

    def ready() -> bool:
        return monitor.connected() and (recorder is None or _recorder_ready(monitor, recorded))

    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while not ready() and not stop.is_set():
        if time.monotonic() > deadline or first_exited() is not None:
            break
        time.sleep(0.05)
    if stop.is_set():
        return
    exited = first_exited()
    if exited is not None:
        # Refused at start (an invalid parameter): the sim or driver is not started
        # only to be stopped in the middle of its imports.
        print(f"bringup: {exited.name} exited with code {exited.poll()}; stopping the rest",
              file=sys.stderr, flush=True)
        finished.set_result(1)
        return
    source.start()
    if yield_cpu:
        print(f"bringup: {monitor.yield_cpu()}: the loop's processes come first", flush=True)
    last_progress = time.monotonic()
    code = 0
    while not stop.wait(0.05):
        exited = first_exited()
        if exited is not None:
            if exited is source and exited.poll() == 0 and options.duration > 0:
                # Duration reached: the last sample's messages may still be on their way.
                # Lockstep answers every sample, so it waits for them (bounded); on the
                # wall clock the last one may be lost, and a second of silence ends it.
                monitor.wait_for_last(monitor.record.last_index(options.duration),
                                      END_WAIT_S, None if options.timing == "lockstep" else 1.0)
            else:
                print(f"bringup: {exited.name} exited with code {exited.poll()}; stopping the rest",
                      file=sys.stderr, flush=True)
                code = 1
            break
        if not options.quiet and time.monotonic() - last_progress >= 1.0:
            last_progress = time.monotonic()
            print(f"bringup: {monitor.record.progress(options.duration)}", flush=True)
    finished.set_result(code)


def client_call(client):
    """A function that sends ``client`` an empty ``std_srvs/Trigger`` request; its future."""
    from std_srvs.srv import Trigger

    return lambda: client.call_async(Trigger.Request())


def ramp_down(monitor, executor, legs: list[str], ramp_s: float) -> int:
    """Ask every leg's trajectory controller to ramp its gait down; wait for the ramp.

    The ramp runs on the samples' clock (the Arduino's), so the wait is for a
    state of the samples: every leg's theta1d has been exactly 0 (the ramp's end)
    for RAMP_REST_S worth of samples (an emulator held for the host runs slower
    than the wall clock, and this listener may lag behind the controllers).
    Bounded: each request gets ESTOP_TIMEOUT_S to be answered, the wait 3 x
    ``ramp_s`` + 2 s of wall clock (``ramp_s`` is at most ``params.MAX_RAMP_S``).
    Returns how many legs ramp down (a leg that did not answer is left to the
    e-stop that follows).
    """
    from std_srvs.srv import Trigger

    from hipwalk_control.ros.services import call_until_answered

    record = monitor.record
    started = 0
    for leg in legs:
        name = f"{'/' + leg if leg else ''}/trajectory_controller/ramp_down"
        client = monitor.create_client(Trigger, name)
        try:
            if not client.wait_for_service(timeout_sec=ESTOP_TIMEOUT_S):
                print(f"bringup: {name} not available", flush=True)
                continue
            answer = call_until_answered(client_call(client),
                                         lambda: executor.spin_once(timeout_sec=0.01),
                                         ESTOP_TIMEOUT_S, ESTOP_RESEND_S)
            print(f"bringup: {name}: " + (answer.message if answer else "no answer"), flush=True)
            started += bool(answer and answer.success)
        finally:
            monitor.destroy_client(client)
    if started:
        rest = math.ceil(RAMP_REST_S / record.period_s)
        deadline = time.monotonic() + 3.0 * ramp_s + 2.0
        requested = time.monotonic()
        while not record.gait_at_rest(rest):
            if time.monotonic() > deadline:
                print(f"bringup: the ramp down was not heard to its end within "
                      f"{3.0 * ramp_s + 2.0:g} s", flush=True)
                break
            executor.spin_once(timeout_sec=0.05)
        else:
            print(f"bringup: the gait is at rest (theta1d 0 rad for {rest} samples on every "
                  f"leg), {time.monotonic() - requested:.1f} s after the request", flush=True)
    return started


def send_estop(monitor, executor, hardware: bool) -> bool:
    """Call the valve source's ``estop`` (std_srvs/Trigger); True if it answered success."""
    from std_srvs.srv import Trigger

    from hipwalk_control.ros.services import call_until_answered
    from hipwalk_driver.ros.driver_node import NODE_NAME as DRIVER
    from hipwalk_sim.ros.sim_node import NODE_NAME as SIM

    name = f"/{DRIVER if hardware else SIM}/estop"
    client = monitor.create_client(Trigger, name)
    try:
        if not client.wait_for_service(timeout_sec=ESTOP_TIMEOUT_S):
            print(f"bringup: {name} not available: stopping without an e-stop", flush=True)
            return False
        answer = call_until_answered(lambda: client.call_async(Trigger.Request()),
                                     lambda: executor.spin_once(timeout_sec=0.01),
                                     ESTOP_TIMEOUT_S, ESTOP_RESEND_S)
        print(f"bringup: {name}: " + (answer.message if answer else "no answer"), flush=True)
        return bool(answer and answer.success)
    finally:
        monitor.destroy_client(client)


def main(argv: list[str] | None = None) -> int:
    options = parse_args(sys.argv[1:] if argv is None else argv)
    if not options.network:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    # Before any participant and any child: they inherit it (and a recorded run's
    # profile is set only if this chose none).
    dds_said = choose_dds_transport()
    wall_clock = options.timing in ("realtime", "hardware")  # a loop with deadlines
    try:
        # The configuration every node will build, checked before any starts: the
        # parameter files and the -p values of configuration keys, read as rcl reads
        # them (rcl_values.parameter_overrides), then --gait (forwarded last: it wins).
        overrides = parameter_overrides(options.param)
        if options.gait:
            overrides["gait.name"] = options.gait
        if options.ramp is not None:
            overrides["gait.ramp_s"] = float(options.ramp)
        config = load_config(config_dir(), extra_files=options.params_file, overrides=overrides)
        group, legs = build_children(options)
        priority = (config.control.realtime_priority if options.rt_priority is None
                    else options.rt_priority)
        if not wall_clock:
            priority = 0
        if wall_clock and options.cpu_pinning == "auto":
            plan = cpu_plan([child.name for child in group.children],
                            sorted(os.sched_getaffinity(0)))
            for child in group.children:
                if child.name in plan:
                    child.command += runtime.ros_args(cpus=[plan[child.name]])
        recorder, recorded, bag_path = None, None, None
        if options.record:
            bag_path = os.path.abspath(os.path.join(
                options.record, options.bag_name or bag_names.bag_name(config.gait.name, options.legs)))
            bag_names.check_target(bag_path)  # refused now, not after the run
            recorder = build_recorder(options, bag_path, config.gait.name)
            recorded = recorded_topics(options)
            # Deeper DDS buffers for every node of a recorded run (inherited by the children).
            use_recording_profile(os.environ, recorder=False)
    except (ConfigError, FileNotFoundError, bag_names.TargetError) as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return 2

    import rclpy
    from hipwalk_control.ros.realtime import (hold_cpu_wake_latency, poll_idle_cpus,
                                              set_realtime_priority, stop_polling,
                                              trace_collections)
    from hipwalk_control.ros.spin import SPIN_SLICE_S, StopSignals, make_executor
    from rclpy.task import Future

    from hipwalk_bringup.ros.monitor import Monitor

    stop_signals = StopSignals().install()  # SIGTERM ends the run like Ctrl-C
    latency_fd = None
    if wall_clock and options.cpu_latency != "off":
        # A halted CPU woke late and cold: ~40 % of the loop's CPU time (realtime.py).
        latency_fd, said = hold_cpu_wake_latency(0)
        print(f"bringup: {said}", flush=True)
    if priority:
        # One below the loop for bringup's monitor and the recorder (a child: it
        # inherits this): the loop preempts them, but whatever else runs on the
        # machine does not starve them of the messages they must keep up with.
        said = set_realtime_priority(max(1, priority - 1))
        if os.sched_getscheduler(0) == os.SCHED_FIFO:
            print(f"bringup: {said} for bringup and the recorder, {priority} for the sim or "
                  f"driver and the controllers", flush=True)
            for child in group.children:
                # The loop's processes: on two busy cores the normal scheduler delays
                # them by ms (docs/BENCHMARKS.md).
                child.command += runtime.ros_args(realtime_priority=priority)
        else:
            # Not permitted here (no CAP_SYS_NICE, no rtprio limit): said once, and the
            # run goes on as with --rt-priority 0, the monitor's batches yielding.
            print(f"bringup: {said}, and so do the sim or driver and the controllers",
                  flush=True)
            priority = 0
    pollers: list[int] = []
    if latency_fd is not None and priority and options.cpu_latency == "auto":
        # Without a cpuidle driver the request above cannot keep a CPU from halting
        # (realtime.poll_idle_cpus); under SCHED_FIFO the loop preempts a poller at once.
        pollers, said = poll_idle_cpus(sorted(os.sched_getaffinity(0)))
        print(f"bringup: {said}", flush=True)
    rclpy.init(args=[], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    trace_collections()  # the monitor's, only when a bench traces the scheduler
    monitor = Monitor(legs, config, options.settle,
                      time_axis="stamp" if options.hardware else "sequence")
    # rclpy's C++ EventsExecutor in every mode: spun in 0.1 s slices for a whole run,
    # the Python SingleThreadedExecutor grew bringup's native heap by ~50 MiB per
    # minute of two-leg traffic (RssAnon; tracemalloc saw no Python growth), the
    # EventsExecutor stays flat (docs/SAFETY.md, "Long runs").
    executor = make_executor("events")
    executor.add_node(monitor)
    print(f"bringup: {dds_said}", flush=True)
    print(f"bringup: {len(legs)} leg(s), gait {config.gait.name}, {options.timing}, "
          f"{'until Ctrl-C' if options.duration == 0 else f'{options.duration:g} s'}", flush=True)
    finished = Future()
    stop = threading.Event()
    # On the wall clock under the normal scheduler, the monitor's batches yield the CPU to the
    # loop once it runs (CHANGELOG.md); in lockstep the loop waits for
    # nobody's deadline, and a starved listener could overflow its readers' history.
    yield_cpu = wall_clock and not priority
    watcher = threading.Thread(target=_watch, args=(group, monitor, options, finished, stop,
                                                    recorder, recorded, yield_cpu), daemon=True)
    code = 0
    interrupted = False
    try:
        watcher.start()
        # The listener spins here (signals reach this thread); the watcher
        # thread starts and watches the children and completes ``finished``.
        # In slices, so that a signal's flag is seen also while no message flows.
        while not finished.done() and not stop_signals.is_set():
            executor.spin_until_future_complete(finished, timeout_sec=SPIN_SLICE_S)
        if finished.done():
            code = finished.result()
        else:
            interrupted = True
            print("bringup: interrupted, stopping", flush=True)
    finally:
        stop_signals.ignore()
        stop.set()
        watcher.join(timeout=STARTUP_TIMEOUT_S)
        source = group.children[0]
        if (code != 0 or interrupted) and source.process is not None and source.poll() is None:
            if interrupted and config.gaits.ramp_s > 0.0:
                # Stopped by the user: the legs come to rest along the ramp first.
                ramp_down(monitor, executor, legs, config.gaits.ramp_s)
            send_estop(monitor, executor, options.hardware)  # valves safe before anything stops
        group.stop_all()
        if recorder is not None:
            recorder.stop_all(timeout_s=RECORDER_STOP_TIMEOUT_S)  # last: it has heard everything
            status = recorder.children[0].poll()
            if status not in (None, 0) and code == 0:
                print(f"bringup: recorder exited with code {status}", file=sys.stderr, flush=True)
                code = 1
        if code == 0 and options.duration > 0 and finished.done():
            monitor.stop_taking()
            monitor.take_all()  # what arrived since the monitor's last turn
            print(monitor.record.metrics_table(), flush=True)
        executor.shutdown()
        monitor.destroy_node()
        rclpy.try_shutdown()
        stop_polling(pollers)
        if latency_fd is not None:
            os.close(latency_fd)  # the kernel drops the request with the fd
    return code


if __name__ == "__main__":
    raise SystemExit(main())
