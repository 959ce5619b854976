"""How a hipwalk node's process runs: start-up, one executor, clean shutdown on a signal.

:func:`run_node` is every node program's ``main``: it builds the nodes,
applies their runtime parameters (:mod:`hipwalk_control.ros.runtime`:
executor, SCHED_FIFO priority, CPUs), spins them until a signal, a
shut-down context or a node that is done, and lets their reliable readers
catch up before the nodes are destroyed.
"""
from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Callable, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from hipwalk_control.core.params import ConfigError
from hipwalk_control.ros.dds import choose_dds_transport
from hipwalk_control.ros.realtime import (freeze_start_up_heap, set_cpu_affinity,
                                          set_realtime_priority, trace_collections)
from hipwalk_control.ros.runtime import Runtime, runtime_of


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


def make_executor(kind: str) -> Executor:
    """The executor the nodes spin in: ``single`` or ``events``.

    ``single`` is rclpy's pure-Python ``SingleThreadedExecutor``; ``events``
    its C++ ``EventsExecutor`` (rclpy >= 7.1.4, experimental), which needs
    less than half the CPU per control period here (docs/BENCHMARKS.md).
    bringup picks ``events`` in every timing mode (lockstep 1.3-1.4 sim-s
    per wall-s with it, 0.76-0.83 with ``single``); a node started on its own
    (``ros2 run``) spins ``single`` unless its ``runtime.executor`` parameter
    says otherwise (:mod:`hipwalk_control.ros.runtime`).
    """
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    return SingleThreadedExecutor()


def spin_until_stopped(nodes: Sequence[Node], stop: StopSignals, executor_kind: str = "single"
                       ) -> None:
    """Spin ``nodes`` until a signal, a shut-down context, or a node's ``done``.

    One executor (:func:`make_executor` of ``executor_kind``) for the whole
    run: ``rclpy.spin_once(node)`` adds and removes the node on every call,
    which makes the executor rebuild its wait-set generator each time.
    """
    executor = make_executor(executor_kind)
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


def apply_runtime(runtime: Runtime, program: str) -> None:
    """Put every thread of this process under the priority and on the CPUs ``runtime`` names.

    Every thread, not only this one: the DDS threads exist since the first
    node was built (the parameters are read from the nodes); the threads
    started later inherit it from their creators. Said on stdout, as is a
    refusal (not permitted: the process runs on normally).
    """
    if runtime.realtime_priority:
        print(f"{program}: {set_realtime_priority(runtime.realtime_priority, every_thread=True)}",
              flush=True)
    if runtime.cpus:
        print(f"{program}: {set_cpu_affinity(set(runtime.cpus), every_thread=True)}", flush=True)


def run_node(factory: Callable[[], Node | Sequence[Node]], program: str,
             args: list[str] | None = None) -> int:
    """Create the node (or nodes of one process), spin until Ctrl-C, SIGTERM or shutdown.

    An invalid parameter (a configuration parameter or a runtime one,
    :mod:`hipwalk_control.ros.runtime`) ends the program with one line on
    stderr and exit code 2; Ctrl-C or SIGTERM ends it quietly with exit code
    0, as does a node that sets its ``done`` attribute. The exit code is the
    largest ``exit_code`` attribute of the nodes (0 without one). Once the
    nodes exist, their runtime parameters are applied (:func:`apply_runtime`)
    and they spin in the executor those name. Once spinning ends, each
    node's ``stop_publishing()`` is called if it has one; then, before the
    nodes are destroyed, :func:`flush_publishers` lets the reliable readers
    catch up (bounded; a topic still unacknowledged is named on stderr).
    """
    stop = StopSignals().install()
    choose_dds_transport()
    rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    nodes: list[Node] = []
    try:
        try:
            made = factory()
            nodes = list(made) if isinstance(made, (list, tuple)) else [made]
            runtime = runtime_of(nodes)
        except (ConfigError, ParameterException) as exc:
            print(f"{program}: invalid parameter: {exc}", file=sys.stderr, flush=True)
            return 2
        except ValueError as exc:
            print(f"{program}: {exc}", file=sys.stderr, flush=True)
            return 2
        apply_runtime(runtime, program)
        freeze_start_up_heap()
        trace_collections()  # only when a bench traces the scheduler
        spin_until_stopped(nodes, stop, runtime.executor)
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
