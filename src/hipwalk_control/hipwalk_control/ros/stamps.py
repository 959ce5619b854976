"""Message stamps from integer nanoseconds (reading them: :mod:`hipwalk_control.core.stamps`)."""
from __future__ import annotations

from builtin_interfaces.msg import Time


def to_stamp(ns: int) -> Time:
    """Integer nanoseconds as a message stamp."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
