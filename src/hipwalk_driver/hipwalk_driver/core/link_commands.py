"""What the host commands each leg's valve, and the frames that carry it (no ROS).

:class:`LegCommands` keeps, for the serial link
(:mod:`hipwalk_driver.core.link`, under its lock), each leg's enable, the
last valve current sent and when, and the safe set-points of the
configuration; it builds the :class:`~hipwalk_driver.core.codec.ConfigFrame`
(watchdog, period, safe set-point and limits per leg) and the
:class:`~hipwalk_driver.core.codec.CommandFrame` (every leg's set-point: the
commanded current in DAC counts, clamped to the command limits, or the safe
set-point of a leg not enabled).
"""
from __future__ import annotations

from hipwalk_driver.core import codec
from hipwalk_driver.core.calibration import DriverConfig

_U32 = 0xFFFFFFFF


class LegCommands:
    """The set-points of ``n_legs`` legs (not thread-safe: the link's lock guards it)."""

    def __init__(self, n_legs: int) -> None:
        self.n_legs = n_legs
        self.enabled = [False] * n_legs
        self.current_a: list[float | None] = [None] * n_legs  # last current sent per leg (A), None: safe
        self.at_s: list[float | None] = [None] * n_legs       # link clock (s) of the last fresh command
        self.safe_counts: list[int] = []
        self._config_legs: tuple[tuple[int, int, int], ...] = ()
        self._heartbeat = 0
        self._config_seq = 0

    def set_safe(self, config: DriverConfig, safe_current_a: list[float]) -> None:
        """The safe set-point of each leg from its safe valve current (A).

        Raises ValueError if one is outside that leg's command limits.
        """
        self.safe_counts = []
        legs = []
        for i in range(self.n_legs):
            low, high = config.dac_range(i)
            safe = config.calibration[i].valve.to_counts(safe_current_a[i], config.dac_bits)
            if not low <= safe <= high:
                raise ValueError(f"leg {i}: the safe valve current {safe_current_a[i]} A "
                                 f"({safe} counts) is outside the command limits")
            self.safe_counts.append(safe)
            legs.append((safe, low, high))
        self._config_legs = tuple(legs)

    def config_frame(self, watchdog_ms: float, period_us: int) -> codec.ConfigFrame:
        """The next ConfigFrame (its configuration sequence one further)."""
        self._config_seq = (self._config_seq + 1) & _U32
        return codec.ConfigFrame(self._config_seq, watchdog_ms, period_us, self._config_legs)

    def set(self, leg: int, current_a: float | None, enable: bool, now_s: float | None) -> None:
        """Leg ``leg`` commanded ``current_a`` (A; None: none), enabled or not; ``now_s``:
        the link clock (s) of an enabled fresh command (None: not fresh, the time kept)."""
        self.enabled[leg] = bool(enable)
        self.current_a[leg] = current_a if enable else None
        if enable and now_s is not None:
            self.at_s[leg] = now_s

    def disable_all(self) -> None:
        """Every leg to its safe state."""
        self.enabled = [False] * self.n_legs
        self.current_a = [None] * self.n_legs

    def frame(self, fresh_mask: int, wire_seq: int, config: DriverConfig) -> codec.CommandFrame:
        """The CommandFrame of every leg's set-point now (next heartbeat).

        Parameters
        ----------
        fresh_mask : int
            Legs whose set-point is new in this frame (bit i: leg i).
        wire_seq : int
            The Arduino's ``seq`` of the sensor frame this command answers.
        config : DriverConfig
            Calibration and command limits.
        """
        self._heartbeat = (self._heartbeat + 1) & 0xFF
        setpoints = []
        enable_mask = 0
        for i in range(self.n_legs):
            current = self.current_a[i]
            if self.enabled[i] and current is not None:
                low, high = config.dac_range(i)
                counts = config.calibration[i].valve.to_counts(current, config.dac_bits)
                setpoints.append(min(high, max(low, counts)))
                enable_mask |= 1 << i
            else:
                setpoints.append(self.safe_counts[i])
        return codec.CommandFrame(seq=wire_seq, heartbeat=self._heartbeat,
                                  enable_mask=enable_mask, fresh_mask=fresh_mask & enable_mask,
                                  setpoints=tuple(setpoints))
