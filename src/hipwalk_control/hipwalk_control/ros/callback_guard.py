"""The last line of defence of a node's callbacks: an exception is logged, the node runs on."""
from __future__ import annotations

import functools
import traceback
from typing import Any, Callable

from rclpy.node import Node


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

