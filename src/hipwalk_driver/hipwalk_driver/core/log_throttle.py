"""At most one log line a second for a message that can repeat at the frame rate (no ROS)."""
from __future__ import annotations

#: A log line about refused frames (they can come at the frame rate) at most this often (s).
LOG_THROTTLE_S = 1.0


class LogThrottle:
    """At most one log line per ``period_s`` for a message that can repeat at the frame rate.

    The first occurrence is logged at once; later ones within ``period_s`` of
    the last line are only counted, and the next line says how many there were.
    """

    def __init__(self, period_s: float = LOG_THROTTLE_S) -> None:
        self._period_s = period_s
        self._last_s: float | None = None
        self._quiet = 0

    def due(self, now_s: float) -> int | None:
        """None: stay quiet (counted); else log now, after this many quiet occurrences."""
        if self._last_s is not None and 0.0 <= now_s - self._last_s < self._period_s:
            self._quiet += 1
            return None
        self._last_s = now_s
        quiet, self._quiet = self._quiet, 0
        return quiet


def more(quiet: int) -> str:
    """The suffix of a throttled line: how many occurrences were not logged."""
    return f" ({quiet} more since the last such line)" if quiet else ""
