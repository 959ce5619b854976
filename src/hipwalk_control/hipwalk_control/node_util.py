"""What every hipwalk node shares: start-up, clean shutdown, stamps.

Kept here so that each node file holds only its own wiring.
"""
from __future__ import annotations

import signal
import sys
import threading
from typing import Callable

import rclpy
from builtin_interfaces.msg import Time
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from hipwalk_control.params import ConfigError


def stamp_ns(stamp: Time) -> int:
    """A message stamp as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def to_stamp(ns: int) -> Time:
    """Integer nanoseconds as a message stamp."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def samples_elapsed(gap_ns: int, period_ns: int) -> int:
    """Whole control periods in a stamp gap (at least 1): lost samples widen dt."""
    return max(1, round(gap_ns / period_ns))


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

    def __call__(self, signum: int, frame: object) -> None:  # noqa: ARG002
        if not self.event.is_set():
            self.reason = signal.Signals(signum).name
        self.event.set()

    def install(self) -> "StopSignals":
        """Route SIGINT and SIGTERM here (main thread only)."""
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, signal.getsignal(signal.SIGINT))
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


def spin_until_stopped(node: Node, stop: StopSignals) -> None:
    """Spin ``node`` until a signal, a shut-down context, or ``node.done``."""
    while rclpy.ok() and not stop.is_set() and not getattr(node, "done", False):
        try:
            rclpy.spin_once(node, timeout_sec=SPIN_SLICE_S)
        except ExternalShutdownException:
            return


def run_node(factory: Callable[[], Node], program: str, args: list[str] | None = None) -> int:
    """Create the node, spin it until Ctrl-C, SIGTERM or shutdown, and clean up.

    An invalid parameter ends the program with one line on stderr and exit
    code 2; Ctrl-C or SIGTERM ends it quietly with exit code 0, as does a
    node that sets its ``done`` attribute.
    """
    stop = StopSignals().install()
    rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = None
    try:
        try:
            node = factory()
        except (ConfigError, ParameterException) as exc:
            print(f"{program}: invalid parameter: {exc}", file=sys.stderr, flush=True)
            return 2
        except ValueError as exc:
            print(f"{program}: {exc}", file=sys.stderr, flush=True)
            return 2
        spin_until_stopped(node, stop)
    except ExternalShutdownException:
        pass
    finally:
        stop.ignore()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return getattr(node, "exit_code", 0) if node is not None else 0
