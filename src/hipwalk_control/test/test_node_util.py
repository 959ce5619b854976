"""Signals end a node by a flag, never by an exception raised mid-conversion."""
import os
import resource
import signal
import subprocess
import sys

import pytest

from hipwalk_control.node_util import (RT_PRIORITY_ENV, StopSignals, realtime_priority_from_env,
                                       samples_elapsed, set_realtime_priority)


@pytest.fixture
def restore_handlers():
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for number, handler in saved.items():
        signal.signal(number, handler)


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_sets_the_flag_and_raises_nothing(restore_handlers, number):
    stop = StopSignals().install()
    assert not stop.is_set()
    os.kill(os.getpid(), number)  # delivered to this (main) thread before kill returns
    assert stop.is_set()
    assert stop.reason == signal.Signals(number).name


def test_the_first_signal_names_the_stop(restore_handlers):
    stop = StopSignals().install()
    os.kill(os.getpid(), signal.SIGTERM)
    os.kill(os.getpid(), signal.SIGINT)
    assert stop.reason == "SIGTERM"


def test_while_shutting_down_signals_are_ignored(restore_handlers):
    stop = StopSignals().install()
    stop.ignore()
    os.kill(os.getpid(), signal.SIGINT)  # would end pytest if not ignored
    assert not stop.is_set()


def test_lost_samples_widen_the_step():
    assert samples_elapsed(1_000_000, 1_000_000) == 1
    assert samples_elapsed(3_100_000, 1_000_000) == 3
    assert samples_elapsed(0, 1_000_000) == 1


def test_the_realtime_priority_comes_from_the_environment_and_is_checked():
    assert realtime_priority_from_env({}) == 0
    assert realtime_priority_from_env({RT_PRIORITY_ENV: "50"}) == 50
    for bad in ("100", "-1", "high", "1.5"):
        with pytest.raises(ValueError, match="0..99"):
            realtime_priority_from_env({RT_PRIORITY_ENV: bad})
    assert set_realtime_priority(0) == "normal scheduler"


def test_a_realtime_priority_is_set_for_the_thread_and_the_threads_it_starts():
    # In a child process: this one's scheduling must not change.
    script = (
        "import os, threading\n"
        "from hipwalk_control.node_util import set_realtime_priority\n"
        "print(set_realtime_priority(20))\n"
        "seen = []\n"
        "t = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))\n"
        "t.start(); t.join()\n"
        "print(os.sched_getscheduler(0) == os.SCHED_FIFO, seen[0] == os.SCHED_FIFO,\n"
        "      os.sched_getparam(0).sched_priority)\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=60, check=True).stdout.splitlines()
    permitted = os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= 20
    if permitted:
        assert out == ["SCHED_FIFO priority 20", "True True 20"]
    else:
        assert out[0].startswith("SCHED_FIFO priority 20 not permitted") and out[1] == "False False 0"
