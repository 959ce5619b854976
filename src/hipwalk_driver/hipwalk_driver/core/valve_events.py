"""The emulated valves' safe-state transitions, timed from each leg's last command (no ROS).

Every safe-state transition of a leg in the emulator
(:mod:`hipwalk_driver.core.emulator`) is a :class:`ValveEvent`, with the time
since that leg's last valid command on the emulator's clock and on the wall
clock (``arduino_emulator --events`` writes them as JSON lines): that is how
the watchdog bound (safe within watchdog + one period of the last command)
is measured.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class ValveEvent:
    """A leg's valve entering (``safe``) or leaving (``active``) its safe state."""

    event: str                  # "safe" | "active"
    leg: int
    reason: str                 # safe: "watchdog" | "disabled" | "configured" | "reset"; active: "command"
    t_us: int                   # emulator clock at the transition (us since start, not wrapped)
    wall_ns: int                # time.monotonic_ns() at the transition
    last_command_t_us: int | None
    last_command_wall_ns: int | None

    @property
    def elapsed_ms(self) -> float | None:
        """Emulator-clock time from the leg's last valid command to this event (ms)."""
        if self.last_command_t_us is None:
            return None
        return (self.t_us - self.last_command_t_us) * 1e-3

    @property
    def elapsed_wall_ms(self) -> float | None:
        """Wall-clock time from the leg's last valid command to this event (ms)."""
        if self.last_command_wall_ns is None:
            return None
        return (self.wall_ns - self.last_command_wall_ns) * 1e-6

    def as_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["elapsed_ms"] = self.elapsed_ms
        out["elapsed_wall_ms"] = self.elapsed_wall_ms
        return out


class ValveEventLog:
    """Turns the supervisor's safe mask, watched after every change, into events.

    Parameters
    ----------
    n_legs : int
        Legs of the emulated Arduino.
    safe_mask : int
        The safe mask at the start (no transition from it is an event).
    on_event : callable, optional
        Called with every event as it happens.
    """

    def __init__(self, n_legs: int, safe_mask: int,
                 on_event: Callable[[ValveEvent], None] | None = None) -> None:
        self.n_legs = n_legs
        self.events: list[ValveEvent] = []
        self._on_event = on_event
        self.prev_safe_mask = safe_mask
        self.forget_commands()

    def forget_commands(self) -> None:
        """No leg has been commanded (at the Arduino's reset)."""
        self._last_command_t_us: list[int | None] = [None] * self.n_legs
        self._last_command_wall_ns: list[int | None] = [None] * self.n_legs

    def commanded(self, leg: int, t_us: int, wall_ns: int) -> None:
        """Leg ``leg`` took a fresh, enabled command at ``t_us`` (emulator clock) / ``wall_ns``."""
        self._last_command_t_us[leg] = t_us
        self._last_command_wall_ns[leg] = wall_ns

    def record(self, safe_mask: int, t_us: int, wall_ns: int, safe_reason: str) -> None:
        """An event per leg whose bit in ``safe_mask`` changed; ``safe_reason`` for those made safe."""
        changed = safe_mask ^ self.prev_safe_mask
        self.prev_safe_mask = safe_mask
        for i in range(self.n_legs):
            bit = 1 << i
            if not changed & bit:
                continue
            if safe_mask & bit:
                event = ValveEvent("safe", i, safe_reason, t_us, wall_ns,
                                   self._last_command_t_us[i], self._last_command_wall_ns[i])
            else:
                event = ValveEvent("active", i, "command", t_us, wall_ns,
                                   self._last_command_t_us[i], self._last_command_wall_ns[i])
            self.events.append(event)
            if self._on_event is not None:
                self._on_event(event)
