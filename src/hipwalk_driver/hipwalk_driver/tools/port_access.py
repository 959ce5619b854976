"""The serial port as the rig tools (flash, calibrate, rig_check) take it, and their refusal.

A tool talks to the Arduino alone: it opens the port exclusively, as the
driver does, so a port held by ``driver_node`` or ``bringup`` is refused
in one line instead of two processes writing commands to one valve.
"""
from __future__ import annotations

import errno
import os

import serial

from hipwalk_driver.core.serial_io import open_serial


class Refused(Exception):
    """A condition a rig tool refuses: the message is the one line it prints, exit code 2."""


def require_port(port: str) -> None:
    """Refused if there is no device ``port``."""
    if not os.path.exists(port):
        raise Refused(f"port {port} is not there (is the Arduino plugged in?)")


def open_exclusive(port: str, baud: int) -> serial.Serial:
    """``port`` opened as the driver opens it (:func:`hipwalk_driver.core.serial_io.open_serial`).

    Raises
    ------
    Refused
        The port is not there, is held by another process (the driver?), or
        cannot be opened (the reason).
    """
    require_port(port)
    try:
        return open_serial(port, baud)
    except (serial.SerialException, OSError, ValueError) as exc:
        text = str(exc)
        if getattr(exc, "errno", None) in (errno.EAGAIN, errno.EBUSY) or "lock" in text.lower():
            raise Refused(f"port {port} is busy (held by another process: is driver_node or "
                          f"bringup using it? Stop it first)") from None
        raise Refused(f"cannot open {port}: {text}") from None
