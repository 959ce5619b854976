"""bringup's children: a process group of their own, in bringup's session, and none
outlives bringup."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from hipwalk_bringup.ros.children import ChildGroup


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



# A parent that starts one child from a thread that then ends (as bringup's watcher does),
# says so, and waits to be killed. The child writes, when SIGTERM comes, the signal and
# the time (CLOCK_MONOTONIC: one clock for every process of the machine).
_PARENT = """
import sys, threading, time
from hipwalk_bringup.ros.children import ChildGroup

group = ChildGroup()
group.add("child", [sys.executable, "-c", sys.argv[1], sys.argv[2]])
starter = threading.Thread(target=group.start_all)
starter.start()
starter.join()
print(group.children[0].process.pid, flush=True)
time.sleep(120)
"""
_CHILD = """
import signal, sys, time

def stopped(signum, frame):
    with open(sys.argv[1], "w") as out:
        out.write(f"{signal.Signals(signum).name} {time.monotonic()!r}")
    sys.exit(0)

signal.signal(signal.SIGTERM, stopped)
open(sys.argv[1] + ".ready", "w").close()
time.sleep(120)
"""


def _within(predicate, what: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def test_a_child_gets_sigterm_when_its_parent_is_killed_not_when_the_starting_thread_ends(
        tmp_path):
    """kill -9 of the parent: the kernel sends the child SIGTERM (its parent-death signal).

    The signal follows the thread that forked the child: a child forked by a
    thread that has ended would get it at once, long before the kill.
    """
    marker = tmp_path / "signal"
    parent = subprocess.Popen([sys.executable, "-c", _PARENT, _CHILD, str(marker)],
                              stdout=subprocess.PIPE, text=True)
    child_pid = None
    try:
        child_pid = int(parent.stdout.readline())
        _within(lambda: (tmp_path / "signal.ready").exists(), "the child's handler")
        killed = time.monotonic()
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=60)
        # A generous bound: the signal comes at once.
        _within(lambda: marker.exists() and marker.read_text(), "the parent-death signal")
        name, at = marker.read_text().split()
        assert name == "SIGTERM" and float(at) >= killed, (name, float(at) - killed)
    finally:
        if parent.poll() is None:
            parent.kill()
        if child_pid is not None:
            try:
                os.kill(child_pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
