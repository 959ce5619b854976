"""Faults on the emulated serial line, switchable at run time (no ROS).

:class:`FaultInjector` holds the emulator's faults
(:mod:`hipwalk_driver.core.emulator`, its ``--control`` datagrams):

* ``corrupt P``: each frame is damaged with probability P (a flipped byte,
  or a burst of garbage bytes before it);
* ``drop P``: each frame is dropped with probability P;
* ``stall S``: no frame is sent for S seconds;
* ``unplug S [reset]``: the cable is pulled for S seconds; with ``reset``
  the Arduino restarts when it is back;
* ``clear``: no fault.

The S of ``stall`` and ``unplug`` count on the clock the injector is given
(the emulator's fault clock: the wall clock, or its own clock in host lockstep).
"""
from __future__ import annotations

import random
import threading
from typing import Callable

#: The control-socket command words this module answers.
COMMANDS = ("corrupt", "drop", "stall", "unplug", "clear")


class FaultInjector:
    """The faults in force (plain attributes: set from any thread).

    Parameters
    ----------
    seed : int
        Seed of the fault draws.
    clock_us : callable
        The clock (us) the timed faults count on.
    lock : threading.Lock
        Held while a timed fault is set, so it starts between two periods.
    """

    def __init__(self, seed: int, clock_us: Callable[[], int], lock: threading.Lock) -> None:
        self._rng = random.Random(seed)
        self._clock_us = clock_us
        self._lock = lock
        self.corrupt_rate = 0.0
        self.drop_rate = 0.0
        self._stall_until_us = 0
        self._unplug_until_us = 0
        self._unplug_reset = False

    # --- switching ------------------------------------------------------------------
    def set_faults(self, corrupt: float | None = None, drop: float | None = None) -> None:
        """Probability per frame of corrupting / dropping it (None: unchanged)."""
        for name, value in (("corrupt", corrupt), ("drop", drop)):
            if value is not None and not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} probability must be in 0..1, got {value!r}")
        if corrupt is not None:
            self.corrupt_rate = corrupt
        if drop is not None:
            self.drop_rate = drop

    def stall(self, seconds: float) -> None:
        """Send nothing for ``seconds`` (the Arduino keeps running)."""
        with self._lock:  # between two ticks: exactly S x rate_hz periods in lockstep
            self._stall_until_us = self._clock_us() + round(seconds * 1e6)

    def unplug(self, seconds: float, reset: bool = False) -> None:
        """Pull the cable for ``seconds``; ``reset``: the Arduino restarts when it is back."""
        with self._lock:
            self._unplug_reset = reset
            self._unplug_until_us = self._clock_us() + round(seconds * 1e6)

    def clear(self) -> None:
        """No fault (a pulled cable goes back in at the next period)."""
        with self._lock:
            self.corrupt_rate = self.drop_rate = 0.0
            self._stall_until_us = 0
            self._unplug_until_us = min(self._unplug_until_us, self._clock_us())

    def control(self, name: str, args: list[str]) -> bool:
        """Apply one command (:data:`COMMANDS`); False if it is none of their forms.

        ValueError if an argument is malformed or out of range.
        """
        if name == "corrupt" and len(args) == 1:
            self.set_faults(corrupt=float(args[0]))
        elif name == "drop" and len(args) == 1:
            self.set_faults(drop=float(args[0]))
        elif name == "stall" and len(args) == 1:
            self.stall(float(args[0]))
        elif name == "unplug" and len(args) in (1, 2) and args[1:] in ([], ["reset"]):
            self.unplug(float(args[0]), reset=args[1:] == ["reset"])
        elif name == "clear" and not args:
            self.clear()
        else:
            return False
        return True

    # --- applying -------------------------------------------------------------------
    def stalled(self, now_us: int) -> bool:
        """True while a ``stall`` is in force at ``now_us``."""
        return now_us < self._stall_until_us

    def unplugged(self, now_us: int) -> bool:
        """True while the cable is out at ``now_us``."""
        return now_us < self._unplug_until_us

    def replug(self) -> bool | None:
        """After an unplug has run out: whether the Arduino restarts (the unplug is over
        once asked); None if no unplug was pending."""
        if self._unplug_until_us <= 0:
            return None
        self._unplug_until_us = 0
        reset, self._unplug_reset = self._unplug_reset, False
        return reset

    def mangle(self, wire: bytes) -> tuple[str, bytes]:
        """What the line does to one frame: ('dropped', b''), ('corrupted', damaged bytes)
        or ('intact', ``wire``)."""
        if self.drop_rate and self._rng.random() < self.drop_rate:
            return "dropped", b""
        if self.corrupt_rate and self._rng.random() < self.corrupt_rate:
            return "corrupted", self._corrupt(wire)
        return "intact", wire

    def _corrupt(self, wire: bytes) -> bytes:
        data = bytearray(wire)
        if self._rng.random() < 0.5:
            index = self._rng.randrange(len(data))  # may hit the delimiter: two frames merge
            data[index] ^= self._rng.randrange(1, 256)
            return bytes(data)
        garbage = bytes(self._rng.randrange(256) for _ in range(self._rng.randrange(1, 24)))
        return garbage + bytes(data)
