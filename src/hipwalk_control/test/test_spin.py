"""Signals end a node by a flag, never by an exception raised mid-conversion."""
import os
import signal

import pytest

from hipwalk_control.ros.spin import StopSignals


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

