"""What every hipwalk node shares: start-up, clean shutdown, stamps.

Kept here so that each node file holds only its own wiring.
"""
from __future__ import annotations

import sys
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


def run_node(factory: Callable[[], Node], program: str, args: list[str] | None = None,
             spin: Callable[[Node], None] | None = None) -> int:
    """Create the node, spin it until Ctrl-C or shutdown, and clean up.

    An invalid parameter ends the program with one line on stderr and exit
    code 2; Ctrl-C ends it quietly with exit code 0.
    """
    rclpy.init(args=args)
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
        except Exception:
            if not rclpy.ok():  # Ctrl-C while starting: rclpy already shut the context
                return 0
            raise
        if spin is not None:
            spin(node)
        else:
            rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return getattr(node, "exit_code", 0) if node is not None else 0
