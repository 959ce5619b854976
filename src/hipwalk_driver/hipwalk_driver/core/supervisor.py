"""The Arduino's valve supervisor (failsafe), in Python for the emulator.

A line-by-line twin of ``hipwalk::ValveSupervisor`` in
``firmware/hipwalk_arduino/hipwalk_protocol.h``; the host test program runs
the C++ one on the same scripted frames and times, and
``test/test_cpp_interop.py`` checks both give the same outputs.

Rules (docs/PROTOCOL.md, "Failsafe"):

* Until a valid ConfigFrame arrives every leg is safe at ``default_safe``
  and commands are ignored.
* A command frame counts only if it has this Arduino's leg count and a
  heartbeat different from the previous command's.
* Leg i: enable bit clear -> safe at once; enable and fresh bits set -> the
  set-point, clamped to [min, max], is applied and leg i's watchdog fed.
* :meth:`tick`: a leg whose last fresh command is more than the watchdog
  old goes safe (its watchdog bit is set).

Times are microseconds of a free-running 32-bit clock; differences are
taken modulo 2^32.
"""
from __future__ import annotations

from hipwalk_driver.core.codec import MAX_LEGS, WATCHDOG_CEILING_MS, CommandFrame, ConfigFrame

PERIOD_MIN_US = 250
PERIOD_MAX_US = 20000
_U32 = 0xFFFFFFFF


class ValveSupervisor:
    """Valve outputs of ``n_legs`` legs from the frames received and the time."""

    def __init__(self, n_legs: int, default_safe: int) -> None:
        if not 1 <= n_legs <= MAX_LEGS:
            raise ValueError(f"n_legs must be in 1..{MAX_LEGS}, got {n_legs}")
        self.n_legs = n_legs
        self.safe = [default_safe] * n_legs
        self.min = [default_safe] * n_legs
        self.max = [default_safe] * n_legs
        self.outputs = [default_safe] * n_legs
        self.last_us = [0] * n_legs
        self.configured = False
        self._have_heartbeat = False
        self._last_heartbeat = 0
        self.cmd_seq = 0
        self.active_mask = 0
        self.safe_mask = (1 << n_legs) - 1
        self.watchdog_mask = 0
        self.watchdog_us = WATCHDOG_CEILING_MS * 1000
        self.period_us = 1000

    def on_config(self, frame: ConfigFrame) -> bool:
        """Apply a configuration; False (nothing changed) if it is invalid."""
        if (len(frame.legs) != self.n_legs or not 0 < frame.watchdog_ms <= WATCHDOG_CEILING_MS
                or not PERIOD_MIN_US <= frame.period_us <= PERIOD_MAX_US):
            return False
        if any(not lo <= safe <= hi for safe, lo, hi in frame.legs):
            return False
        for i, (safe, lo, hi) in enumerate(frame.legs):
            self.safe[i], self.min[i], self.max[i] = safe, lo, hi
        self.watchdog_us = frame.watchdog_ms * 1000
        self.period_us = frame.period_us
        self.configured = True
        self._go_safe((1 << self.n_legs) - 1, False)  # a (re)configuration starts safe
        return True

    def on_command(self, frame: CommandFrame, now_us: int) -> bool:
        """Apply a command frame received at ``now_us``; False if it was ignored."""
        if not self.configured or len(frame.setpoints) != self.n_legs:
            return False
        if self._have_heartbeat and frame.heartbeat == self._last_heartbeat:
            return False
        self._have_heartbeat = True
        self._last_heartbeat = frame.heartbeat
        self.cmd_seq = frame.seq
        for i in range(self.n_legs):
            bit = 1 << i
            if not frame.enable_mask & bit:
                self._go_safe(bit, False)
            elif frame.fresh_mask & bit:
                self.outputs[i] = min(self.max[i], max(self.min[i], frame.setpoints[i]))
                self.last_us[i] = now_us & _U32
                self.active_mask |= bit
                self.safe_mask &= ~bit
                self.watchdog_mask &= ~bit
        return True

    def tick(self, now_us: int) -> int:
        """The watchdog, once per sample period; returns the bits of the legs it made safe."""
        tripped = 0
        for i in range(self.n_legs):
            bit = 1 << i
            if self.active_mask & bit and ((now_us - self.last_us[i]) & _U32) > self.watchdog_us:
                tripped |= bit
        if tripped:
            self._go_safe(tripped, True)
        return tripped

    def _go_safe(self, bits: int, by_watchdog: bool) -> None:
        for i in range(self.n_legs):
            bit = 1 << i
            if bits & bit:
                self.outputs[i] = self.safe[i]
                self.active_mask &= ~bit
                self.safe_mask |= bit
                if by_watchdog:
                    self.watchdog_mask |= bit
                else:
                    self.watchdog_mask &= ~bit
