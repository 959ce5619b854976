"""What every hipwalk node shares: start-up, clean shutdown, stamps.

Kept here so that each node file holds only its own wiring.
"""
from __future__ import annotations

import functools
import gc
import os
import signal
import sys
import threading
import time
import traceback
from typing import Any, Callable, Mapping, Sequence

import rclpy
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future

from hipwalk_control.core import safety
from hipwalk_control.core.params import ConfigError


def stamp_ns(stamp: Time) -> int:
    """A message stamp as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def to_stamp(ns: int) -> Time:
    """Integer nanoseconds as a message stamp."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def samples_elapsed(gap_ns: int, period_ns: int) -> int:
    """Whole control periods in a stamp gap (at least 1): lost samples widen dt."""
    return max(1, round(gap_ns / period_ns))


#: Least time between two log lines of a node's unexpected callback errors, s.
CALLBACK_ERROR_LOG_PERIOD_S = 1.0


class CallbackGuard:
    """The last line of defence of a node's callbacks: no exception from one ends the node.

    An exception raised in a callback leaves rclpy's executor, and the node's
    process ends with it (a piston position outside the lever geometry once
    ended the controllers so). :meth:`wrap` gives a callback that catches
    any ``Exception``, calls ``fallback`` with the same arguments (a
    controller answers that input with the valve's safe state), and logs it
    with its traceback: the first one, then at most one line per
    :data:`CALLBACK_ERROR_LOG_PERIOD_S` with the count so far. The node runs on.

    Parameters
    ----------
    node : Node
        Whose logger says it.
    """

    def __init__(self, node: Node) -> None:
        self._logger = node.get_logger()
        self.errors = 0

    def wrap(self, callback: Callable[..., Any],
             fallback: Callable[..., Any] | None = None) -> Callable[..., Any]:
        """``callback`` guarded; ``fallback(*args)`` answers the input it failed on."""
        @functools.wraps(callback)  # the same signature: rclpy inspects it
        def guarded(*args: Any) -> Any:
            try:
                return callback(*args)
            except Exception:  # noqa: BLE001 - the point: nothing a node receives ends it
                self._failed(callback, fallback, args)
                return None

        return guarded

    def _failed(self, callback: Callable[..., Any], fallback: Callable[..., Any] | None,
                args: tuple) -> None:
        trace = traceback.format_exc()
        self.errors += 1
        answer = ""
        if fallback is not None:
            try:
                fallback(*args)
                answer = ", answered with the safe state"
            except Exception as exc:  # noqa: BLE001 - as above
                answer = f", and its fallback failed too ({type(exc).__name__}: {exc})"
        name = getattr(callback, "__qualname__", repr(callback))
        self._logger.error(
            f"unexpected error in {name} ({self.errors} so far){answer}; the node runs on\n"
            f"{trace.rstrip()}", throttle_duration_sec=CALLBACK_ERROR_LOG_PERIOD_S)


#: What the graph says of a publisher whose node it does not know yet.
_UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def _node_of(info) -> str:
    """The fully qualified node name of a publisher's ``TopicEndpointInfo``."""
    if info.node_name == _UNKNOWN_NODE:
        # Its node's name comes later in discovery than the publisher itself.
        return "(a node not yet named)"
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


class WriterWatch:
    """The unexpected publishers of a leg's valve command, as its subscriber sees them.

    The rule is :func:`hipwalk_control.core.safety.unexpected_writers`. Asking the
    graph (``get_publishers_info_by_topic``) costs about 50 us, so
    :meth:`unexpected`, called per command, asks only when the subscription's
    count of matched publishers has changed (a publisher can reach it only
    once matched); :meth:`refresh`, on a timer, asks anyway (a node's name
    can arrive after its publisher in discovery: until then it is
    unexpected, even the leg's own controller, restarted).

    Parameters
    ----------
    node : Node
        The subscribing node.
    subscription : Subscription
        The valve command subscription of one leg.
    expected : str
        The leg's force controller, fully qualified
        (:func:`hipwalk_control.ros.topics.valve_command_writer`).
    """

    def __init__(self, node: Node, subscription, expected: str) -> None:
        self._node = node
        self._subscription = subscription
        self._expected = expected
        self._matched = -1
        self.foreign: list[str] = []

    def unexpected(self) -> list[str]:
        """The unexpected publishers now (fully qualified node names; empty: none)."""
        if self._subscription.get_publisher_count() != self._matched:
            self.refresh()
        return self.foreign

    def refresh(self) -> list[str]:
        """Ask the graph again; the unexpected publishers."""
        matched = self._subscription.get_publisher_count()
        infos = self._node.get_publishers_info_by_topic(self._subscription.topic_name)
        self.foreign = safety.unexpected_writers(map(_node_of, infos), self._expected)
        # The graph may hear of a publisher after it matched: until it has, ask again.
        self._matched = matched if len(infos) >= matched else -1
        return self.foreign


class StopSignals:
    """SIGINT and SIGTERM set a flag; they never raise.

    A Python signal handler runs between two byte codes of the main thread,
    which can be inside rclpy's C++ message conversion: an exception raised
    there (KeyboardInterrupt, as rclpy's own handler chains to) surfaces as
    ``RuntimeError: Unable to convert call argument`` with a traceback instead
    of a clean stop. So the handler only sets this flag, and the spin loops
    poll it in short slices.
    """

    def __init__(self) -> None:
        self.event = threading.Event()
        self.reason = ""  # name of the first signal, e.g. "SIGINT"
        self._signalled = False

    def __call__(self, signum: int, frame: object) -> None:  # noqa: ARG002
        # Only the first signal counts. A second one can come while the first one's
        # handler is inside Event.set(), holding its lock (the parent-death signal
        # comes again as each thread of a dying bringup ends): run in the same thread,
        # its own set() would wait for that lock for ever.
        if self._signalled:
            return
        self._signalled = True
        self.reason = signal.Signals(signum).name
        self.event.set()

    def install(self) -> "StopSignals":
        """Route SIGINT and SIGTERM here (main thread only)."""
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)
        return self

    @staticmethod
    def ignore() -> None:
        """Ignore further signals while shutting down (a second Ctrl-C is harmless)."""
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)

    def is_set(self) -> bool:
        return self.event.is_set()


#: Longest a spin slice blocks before the stop flag is looked at again, s.
SPIN_SLICE_S = 0.1


#: Environment variable that picks the executor of every hipwalk node:
#: ``single`` (default) or ``events``.
EXECUTOR_ENV = "HIPWALK_EXECUTOR"
EXECUTORS = ("single", "events")


def executor_kind() -> str:
    """The executor named by ``HIPWALK_EXECUTOR`` (``single`` if unset); ValueError if unknown."""
    kind = os.environ.get(EXECUTOR_ENV) or "single"
    if kind not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}={kind!r}: expected one of {', '.join(EXECUTORS)}")
    return kind


def make_executor(kind: str) -> Executor:
    """The executor the nodes spin in: ``single`` or ``events``.

    ``single`` is rclpy's pure-Python ``SingleThreadedExecutor``; ``events``
    its C++ ``EventsExecutor`` (rclpy >= 7.1.4, experimental), which needs
    less than half the CPU per control period here (docs/BENCHMARKS.md).
    bringup picks ``events`` in every timing mode (lockstep 1.3-1.4 sim-s
    per wall-s with it, 0.76-0.83 with ``single``); a node started on its own
    (``ros2 run``) spins ``single`` unless ``HIPWALK_EXECUTOR`` says otherwise.
    """
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    return SingleThreadedExecutor()


#: Environment variable with the SCHED_FIFO priority of a node's process (1..99;
#: unset or 0: the normal scheduler). bringup sets it for the sim, the driver
#: and the controllers of a realtime or hardware run (``control.realtime_priority``).
RT_PRIORITY_ENV = "HIPWALK_RT_PRIORITY"


def realtime_priority_from_env(environ: Mapping[str, str] = os.environ) -> int:
    """The priority ``HIPWALK_RT_PRIORITY`` asks for (0 if unset); ValueError if not 0..99."""
    value = environ.get(RT_PRIORITY_ENV, "").strip() or "0"
    try:
        priority = int(value)
    except ValueError:
        priority = -1
    if not 0 <= priority <= 99:
        raise ValueError(f"{RT_PRIORITY_ENV}={value!r}: expected an integer 0..99 "
                         f"(0: the normal scheduler)")
    return priority


def set_realtime_priority(priority: int) -> str:
    """Run this thread, and every thread it starts from now on, under SCHED_FIFO ``priority``.

    Called before ``rclpy.init`` so that the DDS threads inherit it. On a
    2-core machine with other work, the normal scheduler lets a busy process
    delay a 1 kHz loop by milliseconds; SCHED_FIFO runs the loop as soon as
    it is woken (docs/BENCHMARKS.md). The kernel's real-time throttling
    (``sched_rt_runtime_us``) still leaves the rest of the machine 5 %.

    Parameters
    ----------
    priority : int
        1..99 (0: leave the scheduler alone).

    Returns
    -------
    str
        What was done, for the log: the policy set, or why it could not be
        (no CAP_SYS_NICE and no ``rtprio`` limit: the process runs on normally).
    """
    if priority == 0:
        return "normal scheduler"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return (f"SCHED_FIFO priority {priority} not permitted (needs CAP_SYS_NICE or an "
                f"rtprio limit, e.g. '@realtime - rtprio 99' in /etc/security/limits.conf): "
                f"running under the normal scheduler")
    return f"SCHED_FIFO priority {priority}"


#: Fast DDS profile of a graph on one host: UDP on loopback, no shared memory (beside
#: the YAML files; the file says what it sets).
LOCALHOST_PROFILE = "fastdds_localhost.xml"
PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
DISCOVERY_RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"


def choose_dds_transport(environ: dict[str, str] | None = None) -> str:
    """On one host, let Fast DDS talk over loopback UDP instead of shared memory; says what it did.

    Called before ``rclpy.init`` (and before bringup starts its children, who
    inherit the choice). Only for ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
    (bringup's default, and the tests'), only with Fast DDS, and only if no
    Fast DDS profile is set already: then it points Fast DDS at
    :data:`LOCALHOST_PROFILE` and sets the range to SUBNET, because
    rmw_fastrtps builds its own transports for LOCALHOST (shared memory and
    UDP) and would ignore the profile's. The profile keeps the graph on this
    host as LOCALHOST does (UDP bound to 127.0.0.1, discovery by unicast to
    the local participants), so any other node on the machine still finds it.

    Why not shared memory: a process killed with SIGKILL leaves its ports
    behind, and Fast DDS 2.14 gives a dead reader's port to the next process
    that opens it without telling the writers that still hold it. A force
    node restarted after a SIGKILL then never heard the sim's sensor stream
    (0 samples in 114 s, 2 of 20 restarts under load), and the segments of
    every killed process stayed in /dev/shm (docs/RELIABILITY.md, "DDS
    transport").
    """
    from hipwalk_control.core.config_location import config_dir

    environ = os.environ if environ is None else environ
    if environ.get(DISCOVERY_RANGE_ENV, "").strip().upper() != "LOCALHOST":
        return "DDS transports: the middleware's defaults (discovery beyond this host)"
    if environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") != "rmw_fastrtps_cpp":
        return f"DDS transports: {environ['RMW_IMPLEMENTATION']}'s own"
    profile = config_dir() / LOCALHOST_PROFILE
    chosen = environ.get(PROFILE_ENV) or environ.get("FASTDDS_DEFAULT_PROFILES_FILE")
    if chosen and chosen != str(profile):
        return "DDS transports: the Fast DDS profile already set"
    if not profile.is_file():
        return f"DDS transports: the middleware's defaults ({profile} is missing)"
    environ[PROFILE_ENV] = str(profile)
    environ[DISCOVERY_RANGE_ENV] = "SUBNET"  # the profile's transports keep it on this host
    return "DDS transports: UDP on loopback (no shared memory)"


#: Environment variable with the CPUs a node's process runs on ("1", "0,2"; unset:
#: every CPU). bringup sets it on the wall clock (``--cpu-pinning``).
CPUS_ENV = "HIPWALK_CPUS"


def cpus_from_env(environ: Mapping[str, str] = os.environ) -> set[int] | None:
    """The CPUs ``HIPWALK_CPUS`` asks for (None if unset); ValueError if not CPU numbers."""
    value = environ.get(CPUS_ENV, "").strip()
    if not value:
        return None
    try:
        cpus = {int(item) for item in value.split(",")}
    except ValueError:
        cpus = set()
    if not cpus or min(cpus) < 0:
        raise ValueError(f"{CPUS_ENV}={value!r}: expected CPU numbers, e.g. '1' or '0,2'")
    return cpus


def set_cpu_affinity(cpus: set[int]) -> str:
    """Run this thread, and every thread it starts from now on, on ``cpus`` only.

    Called before ``rclpy.init`` so that the DDS threads inherit it. Two
    busy 1 kHz processes on two cores answer sooner each on a core of its
    own than when the scheduler moves them (docs/BENCHMARKS.md).

    Returns
    -------
    str
        What was done, for the log (or why not: a CPU this process may not use).
    """
    try:
        os.sched_setaffinity(0, cpus)
    except OSError as exc:
        return f"CPU affinity {sorted(cpus)} not possible ({exc}): running on every CPU"
    return f"pinned to CPU {','.join(str(cpu) for cpu in sorted(cpus))}"


#: The kernel's PM QoS device for CPU wake-up latency (Linux).
CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"


def hold_cpu_wake_latency(latency_us: int = 0, device: str = CPU_LATENCY_DEVICE
                          ) -> tuple[int | None, str]:
    """Keep every CPU's wake-up latency at most ``latency_us`` while the returned fd is open.

    The kernel's PM QoS request (what ``cyclictest`` does by default): no CPU
    enters an idle state that takes longer than ``latency_us`` to leave. At 0
    an idle CPU polls instead of halting. Measured on this project's 2-core
    VM (the ``haltpoll`` idle driver): code ran about ten times slower after
    a vCPU had halted, and the loop spent about 40 % of its CPU time per
    period on that. Held at 0,
    one leg's CPU per period went from 0.40-0.48 to 0.24-0.31 ms per process
    and its latency p99 from 1.09-1.57 to 0.57-0.77 ms (docs/BENCHMARKS.md,
    "Changes"). The price: idle CPUs spin, so the host sees them busy. The
    request ends when the fd is closed, also when the process is killed.

    Parameters
    ----------
    latency_us : int
        The longest wake-up latency to allow, microseconds (>= 0).
    device : str
        The PM QoS device (a test can pass a plain file).

    Returns
    -------
    (int or None, str)
        The fd to keep open (None if nothing is held) and what was done, for
        the log (or why not: no device, or no write access to it, which
        needs root or a udev rule).
    """
    if latency_us < 0:
        raise ValueError(f"latency_us must be >= 0, got {latency_us}")
    try:
        fd = os.open(device, os.O_WRONLY)
    except OSError as exc:
        return None, (f"CPU wake-up latency left to the system (cannot open {device}: "
                      f"{exc.strerror or exc})")
    try:
        os.write(fd, latency_us.to_bytes(4, sys.byteorder, signed=True))  # an s32, native order
    except OSError as exc:
        os.close(fd)
        return None, f"CPU wake-up latency left to the system ({device}: {exc.strerror or exc})"
    return fd, f"CPU wake-up latency held at {latency_us} us ({device}) while the run lasts"


def freeze_start_up_heap() -> None:
    """Keep what exists now out of every later garbage collection (``gc.freeze``).

    Call once the nodes are built and their kernels compiled. numba, rclpy
    and the compiled kernels leave about a million objects behind; Python's
    full (generation 2) collection walks all of them and was measured to
    stop a node for 50-250 ms, now and then, in the middle of a 1 kHz run
    (docs/BENCHMARKS.md). Frozen, a collection only walks what the run
    itself allocates; reference cycles made later are still collected.
    """
    gc.collect()
    gc.freeze()


def spin_until_stopped(nodes: Sequence[Node], stop: StopSignals) -> None:
    """Spin ``nodes`` until a signal, a shut-down context, or a node's ``done``.

    One executor for the whole run: ``rclpy.spin_once(node)`` adds and removes
    the node on every call, which makes the executor rebuild its wait-set
    generator each time.
    """
    executor = make_executor(executor_kind())
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok() and not stop.is_set() \
                and not any(getattr(node, "done", False) for node in nodes):
            executor.spin_once(timeout_sec=SPIN_SLICE_S)
    except ExternalShutdownException:
        pass
    finally:
        executor.shutdown()


def call_until_answered(send: Callable[[], Future], spin: Callable[[], None], timeout_s: float,
                        resend_after_s: float) -> object | None:
    """The answer to a service request that is sent again while unanswered; None at the bound.

    Only for requests whose repetition changes nothing (a latching e-stop, a
    refused or repeated parameter value). A new client's first request can go
    unanswered for good: ``wait_for_service`` proves only the client's half
    of discovery, and rmw_fastrtps drops a response when the server has not
    matched the client's response reader within 100 ms of the request (the
    server prints "failed to send response (timeout)"; ros2/rmw_fastrtps#390,
    #467). Once one response has arrived, that client's later requests are
    answered.

    Parameters
    ----------
    send : callable
        Sends the request; returns its future.
    spin : callable
        One short turn of whatever spins the client's node.
    timeout_s : float
        Give up after this long, s.
    resend_after_s : float
        Send again after this long without an answer, s.
    """
    deadline = time.monotonic() + timeout_s
    futures: list[Future] = []
    while time.monotonic() < deadline:
        futures.append(send())
        resend_at = min(deadline, time.monotonic() + resend_after_s)
        while time.monotonic() < resend_at:
            answered = next((f for f in futures if f.done()), None)
            if answered is not None:
                return answered.result()
            spin()
    answered = next((f for f in futures if f.done()), None)
    return None if answered is None else answered.result()


#: How long a node that ended by itself (the sim at the end of ``duration_s``)
#: waits for its reliable readers to acknowledge what it published, s. Long
#: enough for one repair: Fast DDS resends unacknowledged data after its next
#: heartbeat, every 3 s by default.
FLUSH_AFTER_DONE_S = 4.0
#: The same after Ctrl-C or SIGTERM, s: well inside the 5 s bringup gives a
#: child to stop, and a reader that is gone (killed) costs no more than this.
FLUSH_AFTER_SIGNAL_S = 1.0
#: rclpy's own topics: nobody depends on their last message.
_UNFLUSHED_TOPICS = ("/rosout", "/parameter_events")


def flush_publishers(nodes: Sequence[Node], timeout_s: float) -> list[str]:
    """Wait until every reliable reader has acknowledged what ``nodes`` published.

    A reliable writer repairs a lost message only while it exists: a process
    that exits right after its last publication takes what its readers have
    not acknowledged with it (a recorder's bag then ends a sample early).
    Best-effort publishers return at once.

    Parameters
    ----------
    nodes : sequence of Node
        The nodes of this process.
    timeout_s : float
        The bound for all publishers together, s.

    Returns
    -------
    list of str
        The topics still not acknowledged by every reader at the bound.
    """
    deadline = time.monotonic() + timeout_s
    late = []
    for node in nodes:
        if not node.context.ok():
            continue  # shut down from outside: its publishers are gone
        for publisher in node.publishers:
            if publisher.topic_name in _UNFLUSHED_TOPICS:
                continue
            remaining_s = max(0.0, deadline - time.monotonic())
            if not publisher.wait_for_all_acked(Duration(nanoseconds=int(remaining_s * 1e9))):
                late.append(publisher.topic_name)
    return late


def run_node(factory: Callable[[], Node | Sequence[Node]], program: str,
             args: list[str] | None = None) -> int:
    """Create the node (or nodes of one process), spin until Ctrl-C, SIGTERM or shutdown.

    An invalid parameter ends the program with one line on stderr and exit
    code 2; Ctrl-C or SIGTERM ends it quietly with exit code 0, as does a
    node that sets its ``done`` attribute. The exit code is the largest
    ``exit_code`` attribute of the nodes (0 without one). Once spinning ends,
    each node's ``stop_publishing()`` is called if it has one; then, before
    the nodes are destroyed, :func:`flush_publishers` lets the reliable
    readers catch up (bounded; a topic still unacknowledged is named on stderr).
    """
    stop = StopSignals().install()
    try:
        priority = realtime_priority_from_env()
    except ValueError as exc:
        print(f"{program}: {exc}", file=sys.stderr, flush=True)
        return 2
    if priority:
        print(f"{program}: {set_realtime_priority(priority)}", flush=True)
    try:
        cpus = cpus_from_env()
    except ValueError as exc:
        print(f"{program}: {exc}", file=sys.stderr, flush=True)
        return 2
    if cpus is not None:
        print(f"{program}: {set_cpu_affinity(cpus)}", flush=True)
    choose_dds_transport()
    rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    nodes: list[Node] = []
    try:
        try:
            made = factory()
            nodes = list(made) if isinstance(made, (list, tuple)) else [made]
        except (ConfigError, ParameterException) as exc:
            print(f"{program}: invalid parameter: {exc}", file=sys.stderr, flush=True)
            return 2
        except ValueError as exc:
            print(f"{program}: {exc}", file=sys.stderr, flush=True)
            return 2
        try:
            executor_kind()  # a wrong HIPWALK_EXECUTOR is refused in one line, before spinning
        except ValueError as exc:
            print(f"{program}: {exc}", file=sys.stderr, flush=True)
            return 2
        freeze_start_up_heap()
        spin_until_stopped(nodes, stop)
        for node in nodes:
            # A node with a thread of its own that publishes (the realtime sim) ends it
            # here: else it publishes on while the flush waits, and into a destroyed node.
            getattr(node, "stop_publishing", lambda: None)()
        timeout_s = FLUSH_AFTER_SIGNAL_S if stop.is_set() else FLUSH_AFTER_DONE_S
        late = flush_publishers(nodes, timeout_s)
        if late:
            print(f"{program}: not acknowledged by every reader within {timeout_s:g} s: "
                  f"{', '.join(late)}", file=sys.stderr, flush=True)
    finally:
        stop.ignore()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return max((getattr(node, "exit_code", 0) for node in nodes), default=0)
