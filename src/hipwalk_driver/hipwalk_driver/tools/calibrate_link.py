"""calibrate's view of the Arduino: raw counts in, one command per frame out.

:class:`RigLink` answers every sensor frame over the serial link
(:class:`hipwalk_driver.core.link.SerialLink`) with the set-points the steps
of :mod:`hipwalk_driver.tools.calibrate` ask for, and collects windows of
frames sampled with those set-points applied; :class:`LinkValveProbe` is one
leg's valve on it, as :func:`hipwalk_driver.core.rig_calibration.find_valve_centre`
probes it.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from hipwalk_driver.core import calibration as cal
from hipwalk_driver.core import codec
from hipwalk_driver.core.link import Sample, SerialLink
from hipwalk_driver.tools.port_access import Refused

#: Samples the valve is given to leave its safe state once enabled, at most.
ENABLE_SAMPLES = 200


# --- the Arduino --------------------------------------------------------------

class RigLink:
    """The serial link as the steps use it: raw counts in, one command per frame out.

    Every sensor frame is answered at once (as the driver does), with the
    leg's valve disabled (safe) unless :meth:`hold` commands it.
    """

    def __init__(self, config: cal.DriverConfig, n_legs: int, period_us: int,
                 safe_current_a: float) -> None:
        self._valve = config.calibration
        self._safe_current_a = safe_current_a
        self._lock = threading.Lock()
        self._frames: list[codec.SensorFrame] | None = None
        self._want = 0
        self._full = threading.Event()
        self._counts: dict[int, int] = {}  # leg -> DAC counts commanded (absent: safe)
        # The wire seq of the first command frame carrying the newest counts: a frame
        # counts for collect() only once the Arduino reports it applied (cmd_seq), so a
        # command late from a busy host never puts the old counts into a window.
        self._applied_from: int | None = None
        self._new_counts = False
        # Set while the steps have said what comes next: the answer to the sample that
        # completes a window waits for it (at most half the watchdog), so that a count is
        # held for its window and not also for however long a busy host takes to decide.
        self._next = threading.Event()
        self._next.set()
        self._next_wait_s = 0.5e-3 * config.watchdog_ms
        self.latest: codec.SensorFrame | None = None
        self.period_s = period_us * 1e-6
        self.link = SerialLink(config, n_legs, period_us, [safe_current_a] * n_legs,
                               on_sample=self._on_sample)

    def _on_sample(self, sample: Sample) -> None:
        frame = sample.frame
        completes = False
        with self._lock:
            self.latest = frame
            if self._frames is not None and len(self._frames) < self._want \
                    and self._applied(frame):
                self._frames.append(frame)
                if len(self._frames) >= self._want:
                    completes = True
                    self._next.clear()
                    self._full.set()
        if completes:  # once per window: later samples are answered at once
            self._next.wait(self._next_wait_s)
        with self._lock:
            commands = dict(self._counts)
            if self._new_counts:
                # This answer is the first to carry the new counts (its seq is the frame's).
                self._applied_from, self._new_counts = frame.seq, False
        if not commands:
            self.link.command(0, self._safe_current_a, False, sample.sequence)
        for leg, counts in commands.items():
            # The link takes a current: the inverse of its valve map gives back these counts.
            self.link.command(leg, self._valve[leg].valve.to_current(counts), True,
                              sample.sequence)

    def _applied(self, frame: codec.SensorFrame) -> bool:
        """Whether ``frame`` was sampled with the newest counts applied (lock held)."""
        if not self._counts:
            return True  # every valve safe: nothing to wait for
        if self._applied_from is None:
            return False
        return (frame.cmd_seq - self._applied_from) & 0xFFFFFFFF < 0x80000000

    def start(self, timeout_s: float) -> None:
        """Start the link; Refused unless a sensor frame arrives within ``timeout_s`` (wall clock)."""
        self.link.start()
        deadline = time.monotonic() + timeout_s
        while self.latest is None:
            if time.monotonic() > deadline:
                snapshot = self.link.snapshot()
                why = snapshot.last_error or snapshot.state.value
                raise Refused(f"no sensor frame from {snapshot.port} within {timeout_s:g} s "
                              f"({why})")
            time.sleep(0.02)

    def release(self) -> None:
        """Every valve safe from the next frame's answer on (enable bits cleared)."""
        with self._lock:
            self._counts.clear()
            self._applied_from, self._new_counts = None, False
            self._next.set()

    def stop(self) -> None:
        """Every valve safe (enable bits cleared), the port closed."""
        self.release()
        self.link.stop()

    def collect(self, samples: int, step: str, commands: dict[int, int] | None = None
                ) -> list[codec.SensorFrame]:
        """The next ``samples`` frames, with ``commands`` (leg -> DAC counts) answered meanwhile."""
        with self._lock:
            counts = dict(commands or {})
            if counts != self._counts or self._applied_from is None:
                self._counts, self._new_counts, self._applied_from = counts, True, None
            self._frames = []
            self._want = samples
            self._full.clear()
            self._next.set()
        # Bounded on the wall clock, generously: samples count the Arduino's time.
        timeout_s = 5.0 + 20.0 * samples * self.period_s
        if not self._full.wait(timeout_s):
            with self._lock:
                got = len(self._frames)
            snapshot = self.link.snapshot()
            error = f": {snapshot.last_error}" if snapshot.last_error else ""
            raise Refused(f"{step}: only {got} of {samples} samples in {timeout_s:.0f} s (link "
                          f"{snapshot.state.value}{error})")
        with self._lock:
            frames, self._frames = self._frames, None
        return frames


class LinkValveProbe:
    """One leg's valve and chamber pressures over a :class:`RigLink` (a ``ValveProbe``)."""

    def __init__(self, rig: RigLink, leg: int, step: str) -> None:
        self._rig, self._leg, self._step = rig, leg, step

    def hold(self, dac_counts: int, samples: int) -> tuple[np.ndarray, bool]:
        frames = self._rig.collect(samples, self._step, {self._leg: int(dac_counts)})
        pressures = np.array([frame.legs[self._leg][:2] for frame in frames], dtype=float)
        safe = any(frame.safe_mask & (1 << self._leg) for frame in frames)
        return pressures, safe

    def enable(self, dac_counts: int) -> None:
        """Command ``dac_counts`` until the Arduino reports the valve out of its safe state."""
        for _ in range(ENABLE_SAMPLES // 10):
            frames = self._rig.collect(10, self._step, {self._leg: int(dac_counts)})
            if not frames[-1].safe_mask & (1 << self._leg):
                return
        raise Refused(f"{self._step}: the Arduino keeps the valve in its safe state "
                      f"(commands refused?)")
