"""SCHED_FIFO, CPU affinity, the CPU wake-up latency request and the idle pollers, each said for the log."""
import os
import resource
import subprocess
import sys
import time

import pytest

from hipwalk_control.ros.realtime import (POLLER_NAME, cpuidle_driver, hold_cpu_wake_latency,
                                          poll_idle_cpus, set_cpu_affinity, set_realtime_priority,
                                          stop_polling)
from graph import process_alive

#: A bound on progress only: a poller under SCHED_IDLE on busy CPUs waits for its slices (s).
POLLER_BOUND_S = 60.0


def test_priority_zero_leaves_the_scheduler_alone():
    assert set_realtime_priority(0) == "normal scheduler"
    assert set_realtime_priority(0, every_thread=True) == "normal scheduler"


def _in_a_child(setup: str, probe: str) -> list[str]:
    """In a fresh interpreter (this one's scheduling must not change): start a thread
    that waits, print what ``setup`` returns, then ``probe`` in the main thread, in a
    thread started after and in the one started before."""
    script = (
        "import os, threading\n"
        "from hipwalk_control.ros import realtime\n"
        "go = threading.Event(); before = []\n"
        f"earlier = threading.Thread(target=lambda: (go.wait(), before.append({probe})))\n"
        "earlier.start()\n"
        f"print({setup})\n"
        "seen = []\n"
        f"t = threading.Thread(target=lambda: seen.append({probe}))\n"
        "t.start(); t.join(); go.set(); earlier.join()\n"
        f"print({probe}, seen[0], before[0])\n")
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60, check=True).stdout.splitlines()


@pytest.mark.parametrize("every_thread", [False, True])
def test_a_realtime_priority_is_set_for_the_thread_and_the_threads_it_starts(every_thread):
    out = _in_a_child(f"realtime.set_realtime_priority(20, every_thread={every_thread})",
                      "(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)")
    permitted = os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= 20
    fifo, other = f"({os.SCHED_FIFO}, 20)", f"({os.SCHED_OTHER}, 0)"
    if permitted:
        # A thread started before: only with every_thread (a node's DDS threads).
        assert out == ["SCHED_FIFO priority 20",
                       f"{fifo} {fifo} {fifo if every_thread else other}"]
    else:
        assert out[0].startswith("SCHED_FIFO priority 20 not permitted")
        assert out[1] == f"{other} {other} {other}"


@pytest.mark.parametrize("every_thread", [False, True])
def test_a_cpu_affinity_is_set_for_the_thread_and_the_threads_it_starts(every_thread):
    cpus = sorted(os.sched_getaffinity(0))
    cpu = max(cpus)
    out = _in_a_child(f"realtime.set_cpu_affinity({{{cpu}}}, every_thread={every_thread})",
                      "sorted(os.sched_getaffinity(0))")
    assert out == [f"pinned to CPU {cpu}", f"[{cpu}] [{cpu}] {[cpu] if every_thread else cpus}"]
    # A CPU this machine does not have: said, and the process runs on.
    assert set_cpu_affinity({4096}).startswith("CPU affinity [4096] not possible")
    assert set_cpu_affinity({4096}, every_thread=True).startswith("CPU affinity [4096] not possible")


def test_the_wake_latency_request_is_one_native_s32_written_to_the_device(tmp_path):
    # The kernel's interface (Documentation/power/pm_qos_interface.rst): a 32-bit
    # signed value in microseconds, in effect while the fd is open.
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    fd, said = hold_cpu_wake_latency(25, str(device))
    try:
        assert fd is not None and said.startswith("CPU wake-up latency held at 25 us")
        assert device.read_bytes() == (25).to_bytes(4, sys.byteorder, signed=True)
    finally:
        os.close(fd)


def test_without_the_device_nothing_is_held_and_it_is_said(tmp_path):
    fd, said = hold_cpu_wake_latency(0, str(tmp_path / "missing"))
    assert fd is None
    assert said.startswith("CPU wake-up latency left to the system (cannot open")
    with pytest.raises(ValueError):
        hold_cpu_wake_latency(-1, str(tmp_path / "missing"))



@pytest.mark.parametrize("content, driver", [("haltpoll\n", "haltpoll"), ("none\n", None),
                                             ("", None), (None, None)])
def test_the_cpuidle_driver_is_read_from_sysfs_and_none_means_there_is_none(tmp_path, content,
                                                                            driver):
    path = tmp_path / "current_driver"
    if content is not None:
        path.write_text(content)
    assert cpuidle_driver(str(path)) == driver


def test_with_a_cpuidle_driver_no_poller_is_started(tmp_path):
    (tmp_path / "current_driver").write_text("intel_idle\n")
    assert poll_idle_cpus([0], str(tmp_path / "current_driver")) == (
        [], "idle CPUs left to the intel_idle cpuidle driver")


def test_without_a_cpuidle_driver_each_cpu_gets_a_pinned_sched_idle_poller(tmp_path):
    (tmp_path / "current_driver").write_text("none\n")
    cpus = sorted(os.sched_getaffinity(0))
    pids, said = poll_idle_cpus(cpus, str(tmp_path / "current_driver"))
    try:
        assert said == (f"no cpuidle driver: CPU {','.join(map(str, cpus))} kept from halting "
                        f"by a SCHED_IDLE poller each while the run lasts")
        assert len(pids) == len(cpus)
        for pid, cpu in zip(pids, cpus):
            assert os.sched_getscheduler(pid) == os.SCHED_IDLE
            assert os.sched_getaffinity(pid) == {cpu}
            assert process_alive(pid)
    finally:
        stop_polling(pids)
    assert not any(map(process_alive, pids))


def test_a_poller_ends_by_itself_when_the_process_that_started_it_is_gone(tmp_path):
    (tmp_path / "current_driver").write_text("none\n")
    script = ("import os\n"
              "from hipwalk_control.ros import realtime\n"
              f"pids, _ = realtime.poll_idle_cpus([0], {str(tmp_path / 'current_driver')!r})\n"
              "print(pids[0], flush=True)\n"
              "os._exit(0)  # gone without stopping it, as after SIGKILL\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    poller = int(out)
    deadline = time.monotonic() + POLLER_BOUND_S
    while process_alive(poller) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not process_alive(poller), f"{POLLER_NAME} {poller} still running {POLLER_BOUND_S} s later"


def test_garbage_collections_are_written_into_the_trace_marker_only_when_named(tmp_path):
    # In a fresh interpreter: this one's gc.callbacks must not change.
    marker = tmp_path / "trace_marker"
    marker.write_text("")
    missing = str(tmp_path / "no" / "trace_marker")
    script = ("import gc, sys\n"
              "from hipwalk_control.ros import realtime\n"
              "print(realtime.trace_collections({}))\n"
              f"print(realtime.trace_collections({{realtime.GC_TRACE_ENV: {missing!r}}}))\n"
              f"print(realtime.trace_collections({{realtime.GC_TRACE_ENV: {str(marker)!r}}}))\n"
              "gc.collect(1)\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=60, check=True)
    assert result.stdout.split() == ["False", "False", "True"], result
    assert result.stderr.count("\n") == 1 and "not traced" in result.stderr, result.stderr
    # One write per event (a trace marker takes each write as one line); the interpreter's
    # own collections at exit may follow.
    assert marker.read_text().startswith("hipwalk gc start 1hipwalk gc stop 1"), marker.read_text()
