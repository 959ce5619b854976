"""The emulator's clocks: the Arduino's ``micros()``, the fault clock, the pacing (no ROS).

The emulator (:mod:`hipwalk_driver.core.emulator`) has two clocks:

* the Arduino's, that of the plant: ``start_us + k * period_us`` after k
  samples since the (emulated) reset, wrapping at 2^32 like ``micros()``
  (:attr:`EmulatorClock.clock_us`);
* the one timed faults (stall, unplug) count on
  (:meth:`EmulatorClock.fault_us`): the wall clock, or in host lockstep the
  periods run since the start (never reset) x period, so S seconds are S x
  rate_hz periods.

:class:`Pacer` runs the periods on the wall clock at absolute deadlines: a
late period is caught up, never skipped unless the process was stopped for
over :data:`RESYNC_AFTER_S`; in host lockstep one held for the host is not
caught up (the emulator's clock never runs ahead of the wall clock).
"""
from __future__ import annotations

import time

_U32 = 0xFFFFFFFF
#: A process stopped for longer than this (s) resynchronises instead of catching up.
RESYNC_AFTER_S = 1.0


class EmulatorClock:
    """Samples since the reset (the Arduino's clock) and periods since the start.

    Parameters
    ----------
    period_us : int
        Sample period (us).
    start_us : int
        The Arduino clock's value at the first sample (near 2^32 to test the wrap).
    """

    def __init__(self, period_us: int, start_us: int = 0) -> None:
        self.period_us = period_us
        self._start_us = start_us & _U32
        self.k = 0          # samples since the reset (the Arduino's clock)
        self.periods = 0    # periods run since the start (never reset)

    def restart(self) -> None:
        """The Arduino reset: its clock starts again from ``start_us``."""
        self.k = 0

    def advance(self) -> None:
        """One period ran."""
        self.k += 1
        self.periods += 1

    def skip(self, samples: int) -> None:
        """The Arduino's clock ran on for ``samples`` periods without samples (a resync)."""
        self.k += samples

    @property
    def t_us(self) -> int:
        """The emulator's clock, us since the reset (not wrapped)."""
        return self.k * self.period_us

    @property
    def clock_us(self) -> int:
        """The Arduino's ``micros()`` now: start_us + t_us, wrapped to 32 bits."""
        return (self._start_us + self.t_us) & _U32

    def fault_us(self, lockstep: bool) -> int:
        """Microseconds on the clock the timed faults count on.

        The wall clock (``time.monotonic_ns()``); in host lockstep
        (``lockstep``) the emulator's own: periods run x period.
        """
        if lockstep:
            return self.periods * self.period_us
        return time.monotonic_ns() // 1000


class Pacer:
    """Absolute deadlines, one per period, on the wall clock."""

    def __init__(self, period_s: float) -> None:
        self._period_s = period_s
        self._next_time = time.monotonic()

    def wait(self, lockstep: bool) -> int | None:
        """Sleep until the next period's deadline.

        Returns
        -------
        int or None
            None, or after the process was stopped for over
            :data:`RESYNC_AFTER_S`: the periods it missed (the deadlines
            start again from now).
        """
        period_s = self._period_s
        self._next_time += period_s
        delay = self._next_time - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
        elif lockstep and delay < -period_s:
            self._next_time = time.monotonic()  # held for the host: no catching up
        elif delay < -RESYNC_AFTER_S:
            # The process was stopped: the Arduino's clock ran on without samples.
            self._next_time = time.monotonic()
            return int(-delay / period_s)
        return None
