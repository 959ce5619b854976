"""The Arduino's microsecond clock mapped onto ROS time (no ROS).

:class:`ArduinoClock` stamps the samples of the serial link
(:mod:`hipwalk_driver.core.link`): the Arduino's 32-bit microsecond clock is
unwrapped (differences modulo 2^32) and mapped onto ROS time with an offset
fixed at the first frame after each (re)connection: stamp = ROS time at which
that first frame was received + (Arduino time since it). Stamps are
therefore exactly one period apart (the Arduino's crystal is the time base
of the control loop) and strictly increasing across reconnections. The
offset includes the first frame's transport delay; how much later each frame
arrives than the least delay seen is its lateness (late frames).
"""
from __future__ import annotations

_U32 = 0xFFFFFFFF


class ArduinoClock:
    """Arduino microseconds -> ROS nanoseconds (see the module docstring)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the anchor: the next frame starts a new epoch (after a reconnect or reset)."""
        self._anchor_ns: int | None = None
        self._elapsed_us = 0
        self._last_us = 0
        self.min_delay_ns: int | None = None

    def stamp(self, t_us: int, rx_ns: int, not_before_ns: int = 0) -> int:
        """ROS time of an Arduino timestamp ``t_us`` received at ``rx_ns``.

        ``not_before_ns``: a new epoch's first stamp is at least this (so stamps
        keep increasing across a reconnection).
        """
        if self._anchor_ns is None:
            self._anchor_ns = max(rx_ns, not_before_ns)
            self._elapsed_us = 0
        else:
            self._elapsed_us += (t_us - self._last_us) & _U32
        self._last_us = t_us
        stamp = self._anchor_ns + self._elapsed_us * 1000
        delay = rx_ns - stamp
        if self.min_delay_ns is None or delay < self.min_delay_ns:
            self.min_delay_ns = delay
        return stamp

    def lateness_ns(self, stamp_ns: int, rx_ns: int) -> int:
        """How much later than the least delay seen this frame arrived (ns, >= 0)."""
        return rx_ns - stamp_ns - (self.min_delay_ns or 0)
