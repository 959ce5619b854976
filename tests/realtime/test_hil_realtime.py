"""The hardware-in-the-loop graph tests of tests/test_hil.py on the wall clock.

The same graph (emulator + real driver + real controllers over a pty) and
the same fault tests, but the emulator runs as the Arduino does, on the
wall clock (no ``--host-lockstep``): whether the loop keeps up with 1 kHz
depends on the host's load, so this is ``make test-hil``, on a quiet
machine. What only this mode checks: tracking with the realtime loop's
latency (RMS limit 0.06 rad instead of 0.02), and the safe-state times on
the wall clock (within the watchdog bound + WALL_MARGIN_MS, as a sign that
the emulator kept real time); the bound on the emulator's clock is asserted
in both modes.
"""
from __future__ import annotations

import pytest

# In the order of tests/test_hil.py (pytest runs them in the order they are imported here:
# the gait first, the check of every transition last).
from test_hil import graph  # noqa: F401  (the module's graph, its emulator on the wall clock)
from test_hil import test_gait_tracks_through_the_driver_and_real_serial_io  # noqa: F401
from test_hil import test_corrupted_bytes_are_counted_and_reported_and_the_loop_goes_on  # noqa: F401
from test_hil import test_dropped_frames_are_reported_as_lost  # noqa: F401
from test_hil import (  # noqa: F401
    test_a_stalled_stream_is_an_error_and_the_valve_goes_safe_within_the_bound)
from test_hil import (  # noqa: F401
    test_an_unplugged_port_is_an_error_retried_and_resumed_without_a_restart)
from test_hil import test_deactivating_the_driver_makes_the_valve_safe_at_once  # noqa: F401
from test_hil import (  # noqa: F401
    test_every_safe_transition_of_the_run_is_explained_and_within_the_bound)


@pytest.fixture(scope="module")
def host_lockstep_s() -> float:
    """The emulator on the wall clock (no host lockstep)."""
    return 0.0
