"""Message stamps as integer nanoseconds, and the control periods between two of them."""
from __future__ import annotations

from builtin_interfaces.msg import Time


def stamp_ns(stamp: Time) -> int:
    """A message stamp as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def to_stamp(ns: int) -> Time:
    """Integer nanoseconds as a message stamp."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def samples_elapsed(gap_ns: int, period_ns: int) -> int:
    """Whole control periods in a stamp gap (at least 1): lost samples widen dt."""
    return max(1, round(gap_ns / period_ns))
