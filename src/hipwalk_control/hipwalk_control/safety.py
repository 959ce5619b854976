"""Fail-safe rules of the valve path, shared by the sim, the driver and the controllers.

No ROS in here. The safe state of a valve is the firmware's
(docs/PROTOCOL.md, "Failsafe"): spool centred (the valve current
``actuator.valve_current_center_a``), both chambers closed, the leg held by
the air it has.

* :class:`ValveGate`: one leg's valve as the sim node applies the commands,
  with the Arduino's rules: a command counts only if its current is finite;
  without a valid command for more than the watchdog (``driver.watchdog_ms``,
  the one number the driver sends to the Arduino) on the sim's own clock the
  valve goes safe, and commands bring it back; a latching e-stop holds it
  safe until reset. Every transition is an event with its stamps, so the
  time to the safe state is measured where it happens.
* :func:`non_finite`: the first non-finite value of a message, by name, for
  the log line that names the source.
* :func:`valve_message`: the wording of a valve's diagnostics, one for the
  sim and the driver.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

#: How a safe valve is described everywhere (diagnostics, logs).
SAFE = "safe (spool centred)"
#: Why a valve is safe (ValveGate.reason, the driver's diagnostics).
IDLE, WATCHDOG, NON_FINITE, DISABLED, ESTOP = "idle", "watchdog", "non-finite", "disabled", "estop"
COMMANDED = "commanded"


def non_finite(values: dict[str, float]) -> str | None:
    """``'name = value'`` of the first non-finite entry of ``values``, or None if all are finite."""
    for name, value in values.items():
        if not math.isfinite(value):
            return f"{name} = {value!r}"
    return None


#: The measured fields of a sensor sample (hipwalk_msgs/HipSensors).
SENSOR_FIELDS = ("chamber_1_pressure_pa", "chamber_2_pressure_pa", "piston_position_m",
                 "knee_angle_rad")


def non_finite_sample(sample) -> str | None:
    """:func:`non_finite` of the :data:`SENSOR_FIELDS` of ``sample`` (any object with them)."""
    return non_finite({name: getattr(sample, name) for name in SENSOR_FIELDS})


def valve_message(reason: str, watchdog_ms: float) -> str:
    """The diagnostics message of a valve in state ``reason`` (see the constants above)."""
    return {
        COMMANDED: "commanded",
        WATCHDOG: f"{SAFE}: no valid command for > {watchdog_ms:g} ms (watchdog)",
        NON_FINITE: f"{SAFE}: non-finite command refused",
        ESTOP: f"{SAFE}: e-stop latched (call the reset service)",
        DISABLED: f"{SAFE}: disabled by its controller",
        IDLE: f"{SAFE}: not commanded yet",
    }[reason]


@dataclass
class ValveGate:
    """One leg's valve: what the plant gets each period, and why.

    Parameters
    ----------
    leg : str
        Leg name (for the events).
    watchdog_s : float
        Safe after more than this without a valid command (s, sim clock).
    period_s : float
        Control period (s): the sim clock is ``k * period_s``.
    """

    leg: str
    watchdog_s: float
    period_s: float
    reason: str = IDLE
    current_a: float | None = None
    last_valid_k: int | None = None
    estopped: bool = False
    refused: bool = False  # the newest command was non-finite
    counts: dict[str, int] = field(default_factory=lambda: {
        "commands": 0, "non_finite": 0, "watchdog_trips": 0, "estops": 0})
    events: list[dict] = field(default_factory=list)

    def command(self, k: int, current_a: float, enable: bool) -> bool:
        """A command arrived while sample ``k`` was the newest; False if refused (non-finite)."""
        self.counts["commands"] += 1
        if not math.isfinite(current_a):
            self.counts["non_finite"] += 1
            self.current_a = None
            self.refused = True
            return False
        self.refused = False
        self.last_valid_k = k
        self.current_a = current_a if enable else None
        return True

    def output(self, k: int) -> float | None:
        """The valve current for the period starting at sample ``k``; None: the safe state."""
        if self.estopped:
            self._to(k, ESTOP)
        elif self.refused:
            self._to(k, NON_FINITE)  # held safe until the next valid command
        elif self.last_valid_k is None:
            self._to(k, IDLE)
        elif (k - self.last_valid_k) * self.period_s > self.watchdog_s + 1e-12:
            if self.reason != WATCHDOG:
                self.counts["watchdog_trips"] += 1
            self._to(k, WATCHDOG)
        elif self.current_a is None:
            self._to(k, DISABLED)
        else:
            self._to(k, COMMANDED)
        return self.current_a if self.reason == COMMANDED else None

    def estop(self, k: int) -> None:
        """Latch the safe state (until :meth:`reset`)."""
        if not self.estopped:
            self.counts["estops"] += 1
        self.estopped = True
        self._to(k, ESTOP)

    def reset(self, k: int) -> None:
        """Release the e-stop; the valve stays safe until the next valid command."""
        if self.estopped:
            self.estopped = False
            self.last_valid_k = None
            self.current_a = None
            self.refused = False
            self._to(k, IDLE)

    def age_ms(self, k: int) -> float | None:
        """Sim time since the last valid command (ms), None if there was none."""
        return None if self.last_valid_k is None else (k - self.last_valid_k) * self.period_s * 1e3

    def _to(self, k: int, reason: str) -> None:
        if reason == self.reason:
            return
        was_safe = self.reason != COMMANDED
        self.reason = reason
        if was_safe and reason != COMMANDED:
            kind = "reason"  # safe before and after: only why changed
        else:
            kind = "active" if reason == COMMANDED else "safe"
        self.events.append({"event": kind, "leg": self.leg, "reason": reason, "k": k,
                            "sim_time_s": k * self.period_s, "elapsed_ms": self.age_ms(k),
                            "monotonic_ns": time.monotonic_ns()})


@dataclass
class SensorWatch:
    """Sensor loss as a controller sees it, on a monotonic clock (s).

    The stream is lost when no fresh sample (one newer than the last) came for
    more than ``timeout_s`` (``control.sensor_timeout_s``); the first fresh
    sample after that ends the loss. :meth:`check` and :meth:`fresh` report
    each edge once, so the node logs it once.
    """

    timeout_s: float
    last_s: float | None = None
    lost: bool = False
    losses: int = 0

    def fresh(self, now_s: float) -> bool:
        """A fresh sample arrived at ``now_s``; True if it ends a loss."""
        self.last_s = now_s
        if self.lost:
            self.lost = False
            return True
        return False

    def check(self, now_s: float) -> bool:
        """True once when the stream has just been lost (no fresh sample for > timeout_s)."""
        if self.lost or self.last_s is None or now_s - self.last_s <= self.timeout_s:
            return False
        self.lost = True
        self.losses += 1
        return True
