"""A bag's default name, and a bag folder refused before the run."""
import datetime as dt

import pytest

from hipwalk_bringup.ros import bag_names


def test_bag_name_carries_date_gait_and_leg_count():
    when = dt.datetime(2026, 3, 1, 14, 5, 9)
    assert bag_names.bag_name("brisk", 2, when) == "2026-03-01_14-05-09_brisk_2leg"
    assert bag_names.bag_name("stroll", 1, when).endswith("_stroll_1leg")
    with pytest.raises(ValueError, match="1 or 2"):
        bag_names.bag_name("brisk", 3, when)


def test_existing_or_unwritable_targets_are_refused_with_a_reason(tmp_path):
    existing = tmp_path / "bag"
    existing.mkdir()
    with pytest.raises(bag_names.TargetError, match="exists already"):
        bag_names.check_target(existing)
    a_file = tmp_path / "file"
    a_file.write_text("x")
    with pytest.raises(bag_names.TargetError, match="Not a directory|not a folder"):
        bag_names.check_target(a_file / "bag")
    with pytest.raises(bag_names.TargetError, match="cannot"):
        bag_names.check_target("/proc/hipwalk-bags/bag")  # not writable, not even for root
    fine = tmp_path / "new" / "deeper" / "bag"
    assert bag_names.check_target(fine) == fine
    assert fine.parent.is_dir() and not fine.exists()
    assert list(fine.parent.iterdir()) == []  # the write probe is gone
