"""Signals end a node by a flag, never by an exception raised mid-conversion."""
import os
import resource
import signal
import subprocess
import sys

import pytest

from hipwalk_control.ros.node_util import (CPUS_ENV, DISCOVERY_RANGE_ENV, LOCALHOST_PROFILE, PROFILE_ENV,
                                       RT_PRIORITY_ENV,
                                       StopSignals, choose_dds_transport, cpus_from_env,
                                       hold_cpu_wake_latency, realtime_priority_from_env,
                                       samples_elapsed, set_cpu_affinity, set_realtime_priority)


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


def _in_a_child(setup: str, probe: str) -> list[str]:
    """In a fresh interpreter (this one's scheduling must not change): print what
    ``setup`` returns, then ``probe`` in the main thread and in a thread started after."""
    script = (
        "import os, threading\n"
        "from hipwalk_control.ros import node_util\n"
        f"print({setup})\n"
        "seen = []\n"
        f"t = threading.Thread(target=lambda: seen.append({probe}))\n"
        "t.start(); t.join()\n"
        f"print({probe}, seen[0])\n")
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60, check=True).stdout.splitlines()


def test_a_realtime_priority_is_set_for_the_thread_and_the_threads_it_starts():
    out = _in_a_child("node_util.set_realtime_priority(20)",
                      "(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)")
    permitted = os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= 20
    if permitted:
        assert out == ["SCHED_FIFO priority 20", f"({os.SCHED_FIFO}, 20) ({os.SCHED_FIFO}, 20)"]
    else:
        assert out[0].startswith("SCHED_FIFO priority 20 not permitted")
        assert out[1] == f"({os.SCHED_OTHER}, 0) ({os.SCHED_OTHER}, 0)"


def test_the_cpus_come_from_the_environment_and_are_checked():
    assert cpus_from_env({}) is None and cpus_from_env({CPUS_ENV: " "}) is None
    assert cpus_from_env({CPUS_ENV: "1"}) == {1}
    assert cpus_from_env({CPUS_ENV: "0,2"}) == {0, 2}
    for bad in ("one", "-1", "1,", "0.5"):
        with pytest.raises(ValueError, match="CPU numbers"):
            cpus_from_env({CPUS_ENV: bad})


def test_a_cpu_affinity_is_set_for_the_thread_and_the_threads_it_starts():
    cpu = max(os.sched_getaffinity(0))
    out = _in_a_child(f"node_util.set_cpu_affinity({{{cpu}}})", "sorted(os.sched_getaffinity(0))")
    assert out == [f"pinned to CPU {cpu}", f"[{cpu}] [{cpu}]"]
    # A CPU this machine does not have: said, and the process runs on.
    assert set_cpu_affinity({4096}).startswith("CPU affinity [4096] not possible")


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


def test_an_unanswered_request_is_sent_again_and_the_first_answer_is_taken():
    from rclpy.task import Future

    from hipwalk_control.ros.node_util import call_until_answered

    sent: list[Future] = []

    def send() -> Future:
        sent.append(Future())
        return sent[-1]

    def spin() -> None:  # the server answers only the second request
        if len(sent) == 2 and not sent[1].done():
            sent[1].set_result("answer")

    assert call_until_answered(send, spin, 5.0, 0.01) == "answer"
    assert len(sent) == 2
    sent.clear()
    assert call_until_answered(send, lambda: None, 0.05, 0.01) is None  # never answered
    assert len(sent) >= 2  # sent again, to the bound


class _Logger:
    """What CallbackGuard asks of a node's logger: error lines, with their throttle."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, float]] = []

    def error(self, message: str, throttle_duration_sec: float) -> None:
        self.lines.append((message, throttle_duration_sec))


class _Node:
    def __init__(self) -> None:
        self.logger = _Logger()

    def get_logger(self) -> _Logger:
        return self.logger


def test_a_callback_that_raises_is_answered_by_its_fallback_logged_and_ends_nothing():
    import inspect

    from hipwalk_control.ros.node_util import CALLBACK_ERROR_LOG_PERIOD_S, CallbackGuard

    node = _Node()
    guard = CallbackGuard(node)
    answered = []

    def on_sample(msg):
        if msg < 0:
            raise ValueError("piston position outside the lever geometry")
        return msg * 2

    guarded = guard.wrap(on_sample, answered.append)
    assert guarded(3) == 6 and not answered and not node.logger.lines
    assert guarded(-1) is None  # raised inside: not out of the callback
    assert answered == [-1] and guard.errors == 1
    (line, throttle), = node.logger.lines
    assert "unexpected error in " in line and "on_sample (1 so far), answered with the safe " \
        "state; the node runs on" in line
    assert "Traceback" in line and "ValueError: piston position outside the lever geometry" in line
    assert throttle == CALLBACK_ERROR_LOG_PERIOD_S
    # rclpy decides from the signature whether a callback gets the message info too.
    assert len(inspect.signature(guarded).parameters) == 1


def test_a_fallback_that_raises_too_is_said_and_still_ends_nothing():
    from hipwalk_control.ros.node_util import CallbackGuard

    node = _Node()
    guard = CallbackGuard(node)

    def broken(*args):
        raise RuntimeError("fallback broken")

    assert guard.wrap(lambda: 1 / 0, broken)() is None
    assert guard.wrap(lambda: 1 / 0)() is None  # no fallback: logged only
    assert guard.errors == 2
    assert "its fallback failed too (RuntimeError: fallback broken)" in node.logger.lines[0][0]
    assert "ZeroDivisionError" in node.logger.lines[1][0]


def test_on_one_host_fast_dds_gets_the_loopback_profile_and_a_range_that_keeps_it():
    environ = {DISCOVERY_RANGE_ENV: "LOCALHOST"}
    assert "loopback" in choose_dds_transport(environ)
    assert environ[PROFILE_ENV].endswith(LOCALHOST_PROFILE) and os.path.isfile(environ[PROFILE_ENV])
    # rmw_fastrtps replaces a profile's transports with its own for LOCALHOST only.
    assert environ[DISCOVERY_RANGE_ENV] == "SUBNET"
    inherited = {**environ, DISCOVERY_RANGE_ENV: "LOCALHOST"}  # a child that asks for it again
    choose_dds_transport(inherited)
    assert inherited == environ


@pytest.mark.parametrize("environ", [
    {},                                                                # beyond this host
    {DISCOVERY_RANGE_ENV: "SUBNET"},
    {DISCOVERY_RANGE_ENV: "LOCALHOST", PROFILE_ENV: "/etc/mine.xml"},  # the user's profile
    {DISCOVERY_RANGE_ENV: "LOCALHOST", "RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"},
])
def test_any_other_choice_of_the_environment_is_left_alone(environ):
    before = dict(environ)
    choose_dds_transport(environ)
    assert environ == before
