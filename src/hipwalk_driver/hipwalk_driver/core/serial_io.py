"""The host's end of the serial line: open, read a burst, write every byte (no ROS).

pyserial opens the port (:func:`open_serial`); on POSIX the reads and writes
go to its file descriptor directly (:func:`read_burst`, :func:`write_all`),
for the serial link (:mod:`hipwalk_driver.core.link`), which reads 1000
frames a second. A port without a file descriptor (a test double) is read
and written through pyserial's own calls.
"""
from __future__ import annotations

import os
import select
import time

import serial


def open_serial(port: str, baud: int) -> serial.Serial:
    """Open ``port`` at ``baud``, exclusively, with 10 ms read and write timeouts."""
    # exclusive: a second driver on the same port fails instead of stealing bytes;
    # write_timeout: a stuck port never blocks the ROS executor for long.
    return serial.Serial(port=port, baudrate=baud, timeout=0.01, write_timeout=0.01,
                         exclusive=True)


def read_burst(port) -> bytes:
    """Whatever has arrived (waiting up to the port's timeout for the first byte)."""
    fd = getattr(port, "fd", None)
    if not isinstance(fd, int):
        return port.read(port.in_waiting or 1)
    # POSIX fast path: one select and one read per burst, instead of pyserial's
    # read(1) + read(rest) (the driver reads 1000 frames a second).
    ready, _, _ = select.select([fd], [], [], port.timeout)
    if not ready:
        return b""
    data = os.read(fd, 4096)
    if not data:  # readable but empty: the device is gone (as pyserial reports it)
        raise serial.SerialException("device reports readiness to read but returned no "
                                     "data (device disconnected?)")
    return data


def write_all(port, data: bytes) -> None:
    """Write every byte, waiting up to the port's ``write_timeout`` for room.

    Not ``Serial.write`` on POSIX: pyserial 3.5 raises its write timeout
    when the clock has run out after a write that took every byte (it
    checks the deadline after ``os.write``), so a thread descheduled for
    10 ms on a loaded machine reported a frame it had sent as unsent
    (seen in the suite under load). Here only a port that has no room
    for the rest within the timeout is a timeout
    (``serial.SerialTimeoutException``).
    """
    fd = getattr(port, "fd", None)
    if not isinstance(fd, int):
        port.write(data)
        return
    view = memoryview(data)
    timeout_s = port.write_timeout  # None: wait as long as it takes
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while True:
        try:
            view = view[os.write(fd, view):]
        except BlockingIOError:  # (pyserial opens the port non-blocking)
            pass
        if not view:
            return
        left_s = None if deadline is None else max(0.0, deadline - time.monotonic())
        if not select.select([], [fd], [], left_s)[1]:
            raise serial.SerialTimeoutException("Write timeout")
