"""Stamps as integer nanoseconds; lost samples widen a controller's step."""
from hipwalk_control.core.stamps import samples_elapsed, stamp_ns
from hipwalk_control.ros.stamps import to_stamp


def test_lost_samples_widen_the_step():
    assert samples_elapsed(1_000_000, 1_000_000) == 1
    assert samples_elapsed(3_100_000, 1_000_000) == 3
    assert samples_elapsed(0, 1_000_000) == 1


def test_a_stamp_and_its_nanoseconds_are_one_value():
    for ns in (0, 1, 999_999_999, 1_000_000_000, 1_765_000_123_456_789):
        stamp = to_stamp(ns)
        assert 0 <= stamp.nanosec < 1_000_000_000
        assert stamp_ns(stamp) == ns
