"""Host lockstep: one rule for both harnesses on when a silent host has gone (no ROS).

In host lockstep (``--host-lockstep S`` of ``arduino_emulator``,
:mod:`hipwalk_driver.core.emulator`, and of ``arduino_simavr``,
:mod:`hipwalk_driver.core.simavr`) a period that sent a sensor frame holds
the harness's clock until the host's answer is on the pty, at most S seconds
of wall clock (a miss). A host whose holds went unanswered for
:data:`HOST_GONE_S` in all has gone: no holding until it speaks again, so the
watchdog, a stall or an unplug play out on the harness's own clock.
"""
from __future__ import annotations

from collections.abc import Iterable

from hipwalk_driver.core import codec

_U32 = 0xFFFFFFFF
#: Host lockstep: a host that has not answered for this long (s of waiting) has gone.
HOST_GONE_S = 10.0


class HostSilence:
    """Seconds of unanswered holding since the host last spoke."""

    def __init__(self) -> None:
        self.silent_s = 0.0

    def spoke(self) -> None:
        """The host sent something: it is there again."""
        self.silent_s = 0.0

    @property
    def gone(self) -> bool:
        """True once :data:`HOST_GONE_S` of holding went unanswered."""
        return self.silent_s >= HOST_GONE_S

    def missed(self, hold_s: float) -> bool:
        """A hold of ``hold_s`` (s) went unanswered; True if the host has gone now."""
        self.silent_s += hold_s
        return self.gone


def answered(frames: Iterable[codec.Frame], seq: int, n_legs: int) -> bool:
    """True if ``frames`` hold the host's answer to sensor frame ``seq``.

    Answered: command frames for ``seq`` or later (modulo 2^32) carry a fresh
    set-point for every leg the newest of them enables (with no leg enabled,
    one such frame).
    """
    fresh = 0
    enabled = None
    for frame in frames:
        if isinstance(frame, codec.CommandFrame) and (frame.seq - seq) & _U32 < 1 << 31:
            fresh |= frame.fresh_mask
            enabled = frame.enable_mask
    return enabled is not None and not enabled & ~fresh & ((1 << n_legs) - 1)
