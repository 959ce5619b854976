"""LoopTiming: the sim's record of publish times, answer latencies and missed deadlines."""
from __future__ import annotations

import pytest

from hipwalk_sim.timing import LoopTiming


def test_a_stall_is_the_longest_period_and_is_placed_in_the_run():
    timing = LoopTiming()
    t = 0.0
    for k in range(3000):
        t += 0.050 if k == 2000 else 0.001      # one 50 ms stall before sample 2000
        timing.published(k, t)
        # Answered 0.3 ms later, except the sample before the stall: after the next one.
        if k != 1999:
            timing.answered(k, t + 0.0003)
        if k == 2000:
            timing.answered(1999, t + 0.0003)
    summary = timing.summary(0.001)
    assert summary["jitter_ms_max"] == pytest.approx(49.0)
    assert summary["jitter_max_at_s"] == pytest.approx(2.049)    # sample 2000, s after sample 0
    assert summary["latency_ms_p50"] == pytest.approx(0.3)
    assert summary["missed_pct"] == pytest.approx(100.0 / 3000)  # 1999 answered after 2000
