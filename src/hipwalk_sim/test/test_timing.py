"""LoopTiming: the sim's record of publish times, answer latencies and missed deadlines."""
from __future__ import annotations

import pytest

from hipwalk_sim.core.timing import CATCH_UP_PERIODS, LoopTiming, next_wake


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


@pytest.mark.parametrize("now_s, expected", [
    (0.0095, (0.0005, 0.010)),   # early: sleep to the deadline
    (0.010, (0.0, 0.010)),       # on time: step now
    (0.015, (0.0, 0.010)),       # a few periods late: step now, catch up
])
def test_a_loop_sleeps_to_its_deadline_and_catches_up_a_little_lateness(now_s, expected):
    sleep_s, deadline_s = next_wake(0.010, now_s, 0.001)
    assert (sleep_s, deadline_s) == pytest.approx(expected)


def test_a_loop_whose_steps_outlast_its_period_still_sleeps():
    # Every step takes 1.5 periods: the loop falls behind without end. It must
    # still sleep (under SCHED_FIFO the commands it waits for come from threads
    # of the same priority on its CPU), once every CATCH_UP_PERIODS steps or so.
    period_s, step_s = 0.001, 0.0015
    now_s, deadline_s, sleeps = 0.0, 0.0, 0
    for _ in range(1000):
        sleep_s, deadline_s = next_wake(deadline_s + period_s, now_s, period_s)
        assert sleep_s >= 0.0
        if sleep_s > 0.0:
            sleeps += 1
            now_s += sleep_s
        now_s += step_s
        assert now_s - deadline_s <= (CATCH_UP_PERIODS + 2) * period_s  # never far behind
    assert 1000 / (2 * CATCH_UP_PERIODS + 4) <= sleeps <= 1000 / CATCH_UP_PERIODS  # ~1 in 22
