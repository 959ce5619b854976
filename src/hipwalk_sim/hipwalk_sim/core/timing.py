"""Timing statistics of a control loop (no ROS in here).

The sim node records, per sample, when it was published and when the
command answering it arrived (monotonic clock of the sim process, the one
place both events are seen), so latency needs no cross-process clock.
A deadline is missed when the answer arrives after the next sample was
published: on the rig, that command would come too late for its period.

Memory is bounded for runs of any length: the latency and period
percentiles are over the newest :data:`HISTORY` samples (a minute at 1 kHz);
the counts, maxima and the missed share are over the whole run.
"""
from __future__ import annotations

import collections

import numpy as np

#: Latencies and publish times kept for the percentiles (the newest ones).
HISTORY = 60_000


class LoopTiming:
    """Publish times, answer latencies and missed deadlines of one leg."""

    def __init__(self, window: int = 4096, history: int = HISTORY) -> None:
        self._published: dict[int, float] = {}
        self._window = window
        self._newest = -1
        self.publish_times: collections.deque[float] = collections.deque(maxlen=history)
        self.latencies_s: collections.deque[float] = collections.deque(maxlen=history)
        self.samples = 0
        self.answered_count = 0
        self.latency_max_s = float("nan")
        self.missed = 0
        self.unanswered = 0

    def published(self, sequence: int, now_s: float) -> None:
        """Sample ``sequence`` was published at ``now_s`` (s, monotonic)."""
        if sequence in self._published:
            return  # a resend keeps the first publish time
        self._published[sequence] = now_s
        self._newest = max(self._newest, sequence)
        self.publish_times.append(now_s)
        self.samples += 1
        stale = sequence - self._window
        if stale in self._published:
            del self._published[stale]
            self.unanswered += 1

    def answered(self, sequence: int, now_s: float) -> None:
        """The command answering ``sequence`` arrived at ``now_s``."""
        sent = self._published.pop(sequence, None)
        if sent is None:
            return  # duplicate or too old
        latency = now_s - sent
        self.latencies_s.append(latency)
        self.answered_count += 1
        if not latency <= self.latency_max_s:
            self.latency_max_s = latency
        if sequence < self._newest:
            self.missed += 1

    def summary(self, period_s: float) -> dict[str, float]:
        """Latency and period-jitter percentiles (ms, newest HISTORY) and the missed share (%)."""
        latency = np.array(self.latencies_s) * 1e3
        periods = np.diff(np.array(self.publish_times)) * 1e3
        jitter = np.abs(periods - period_s * 1e3)
        samples = self.samples
        out = {"samples": float(samples), "answered": float(self.answered_count)}
        for name, values in (("latency_ms", latency), ("jitter_ms", jitter)):
            for label, q in (("p50", 50), ("p99", 99)):
                out[f"{name}_{label}"] = float(np.percentile(values, q)) if values.size else float("nan")
            out[f"{name}_max"] = float(values.max()) if values.size else float("nan")
        out["latency_ms_max"] = self.latency_max_s * 1e3  # over the whole run
        # When the longest period happened (s after the oldest kept publish): a stall at
        # the start and one mid-run have different causes.
        out["jitter_max_at_s"] = (float(self.publish_times[int(np.argmax(jitter)) + 1]
                                        - self.publish_times[0]) if jitter.size else float("nan"))
        unanswered = samples - self.answered_count
        out["missed_pct"] = 100.0 * (self.missed + unanswered) / samples if samples else float("nan")
        return out


#: Periods a realtime loop may run behind its schedule and still catch up back to back.
CATCH_UP_PERIODS = 10


def next_wake(deadline_s: float, now_s: float, period_s: float,
              catch_up_periods: int = CATCH_UP_PERIODS) -> tuple[float, float]:
    """When a fixed-rate loop runs its next step, and how long it sleeps first.

    Parameters
    ----------
    deadline_s : float
        When the next step is due by the schedule, s (monotonic).
    now_s : float
        The time now, s (same clock).
    period_s : float
        The loop period, s (> 0).
    catch_up_periods : int
        How far behind (in periods) the loop still runs its late steps back to back.

    Returns
    -------
    (sleep_s, deadline_s) : tuple of float
        Sleep this long (s, >= 0), then step; ``deadline_s`` is the schedule from then on.

    Notes
    -----
    A little late, the loop steps at once and catches up. Further behind than
    ``catch_up_periods``, it drops the lost time and waits one period: a loop
    whose steps take longer than its period (a loaded machine) then still
    sleeps once every ``catch_up_periods`` steps. Under SCHED_FIFO a loop
    that never sleeps keeps its CPU from every other thread of the same or
    lower priority there (the node's own executor, DDS's receive threads) up
    to the kernel's realtime throttling: the commands it waits for never come.
    """
    if deadline_s > now_s:
        return deadline_s - now_s, deadline_s
    if now_s - deadline_s <= catch_up_periods * period_s:
        return 0.0, deadline_s
    return period_s, now_s + period_s
