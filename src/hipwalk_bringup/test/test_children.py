"""bringup's children: a process group of their own in bringup's session; bringup yields to them."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from hipwalk_bringup.children import ChildGroup

linux_only = pytest.mark.skipif(not hasattr(os, "SCHED_IDLE") or not os.path.isdir("/proc/self/task"),
                                reason="SCHED_IDLE and /proc are Linux's")


def test_a_child_has_a_process_group_of_its_own_in_the_starters_session():
    # Its own group: a terminal's Ctrl-C (sent to the foreground group) reaches bringup
    # only. The same session: the same autogroup, so bringup's SCHED_IDLE counts.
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


@linux_only
def test_yield_puts_every_thread_under_sched_idle_and_leaves_a_running_child_alone():
    # In a process of its own: the policy cannot be undone without privilege.
    script = textwrap.dedent("""
        import json, os, sys, threading
        from hipwalk_bringup.children import ChildGroup, yield_to_children
        group = ChildGroup()
        child = group.add("sleeper", [sys.executable, "-c", "import time; time.sleep(30)"])
        child.start()
        release = threading.Event()
        worker = threading.Thread(target=release.wait)
        worker.start()
        message = yield_to_children()
        threads = {int(t): os.sched_getscheduler(int(t)) for t in os.listdir("/proc/self/task")}
        child_policy = os.sched_getscheduler(child.process.pid)
        release.set()
        worker.join()
        group.stop_all(timeout_s=5.0)
        print(json.dumps({"message": message, "threads": list(threads.values()),
                          "child": child_policy}))
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    assert len(result["threads"]) >= 2  # the main thread and the worker at least
    assert result["threads"] == [os.SCHED_IDLE] * len(result["threads"]), result
    assert result["child"] == os.SCHED_OTHER
    assert result["message"].startswith("SCHED_IDLE for ")
