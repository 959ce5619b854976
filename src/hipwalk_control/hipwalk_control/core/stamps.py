"""Message stamps as integer nanoseconds, and the control periods between two of them.

Plain functions of a stamp's ``sec`` and ``nanosec`` (any object with them: an
rclpy message or one read from a bag), so the core reads stamps without ROS.
Making a stamp needs the message type: :func:`hipwalk_control.ros.stamps.to_stamp`.
"""
from __future__ import annotations

from typing import Any


def stamp_ns(stamp: Any) -> int:
    """A message stamp (``builtin_interfaces/Time``) as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def samples_elapsed(gap_ns: int, period_ns: int) -> int:
    """Whole control periods in a stamp gap (at least 1): lost samples widen dt."""
    return max(1, round(gap_ns / period_ns))
