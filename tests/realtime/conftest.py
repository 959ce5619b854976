"""Realtime hardware-in-the-loop tests (emulator + driver + controllers on the wall clock).

Not part of `make test`: their tracking and failsafe checks depend on the
machine keeping up with 1 kHz in real time, and on a loaded 2-core machine
(or with a cold numba cache in three processes at once) they were seen to
time out. Run them on a quiet machine with `make test-hil`.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from conftest import *  # noqa: E402,F401,F403  (the session's ROS domain and fixtures)
