"""Service calls that survive a dropped first response."""
from __future__ import annotations

import time
from typing import Callable

from rclpy.task import Future


def call_until_answered(send: Callable[[], Future], spin: Callable[[], None], timeout_s: float,
                        resend_after_s: float) -> object | None:
    """The answer to a service request that is sent again while unanswered; None at the bound.

    Only for requests whose repetition changes nothing (a latching e-stop, a
    refused or repeated parameter value). A new client's first request can go
    unanswered for good: ``wait_for_service`` proves only the client's half
    of discovery, and rmw_fastrtps drops a response when the server has not
    matched the client's response reader within 100 ms of the request (the
    server prints "failed to send response (timeout)"). Once one response
    has arrived, that client's later requests are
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
