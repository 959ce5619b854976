"""bringup's children: a process group of their own, in bringup's session."""
from __future__ import annotations

import os
import sys

from hipwalk_bringup.children import ChildGroup


def test_a_child_has_a_process_group_of_its_own_in_the_starters_session():
    # Its own group: a terminal's Ctrl-C (sent to the foreground group) reaches bringup
    # only. The same session: the same autogroup, so the monitor's SCHED_IDLE counts.
    group = ChildGroup()
    child = group.add("sleeper", [sys.executable, "-c", "import time; time.sleep(30)"])
    child.start()
    try:
        pid = child.process.pid
        assert os.getpgid(pid) == pid
        assert os.getsid(pid) == os.getsid(0)
    finally:
        group.stop_all(timeout_s=5.0)
    assert child.poll() is not None

