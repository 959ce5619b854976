"""A pseudo-terminal standing in for the Arduino's USB serial port (no ROS).

:class:`PtyPort` is the emulator's end of the cable
(:mod:`hipwalk_driver.core.emulator`): a raw pty whose slave the host opens
as it opens the board, optionally behind a symlink that follows it across an
unplug (:func:`publish_link`, also used by :mod:`hipwalk_driver.core.simavr`
for the pty of simavr's UART).
"""
from __future__ import annotations

import errno
import os
import select
import tty
from pathlib import Path


def publish_link(link: Path, target: str) -> None:
    """Point the symlink ``link`` at ``target`` atomically (the host never sees a half-made link)."""
    temporary = link.with_name(link.name + ".new")
    temporary.unlink(missing_ok=True)
    os.symlink(target, temporary)
    os.replace(temporary, link)


def remove_link(link: Path | None) -> None:
    """Remove the symlink ``link`` if it is there (None: no link)."""
    if link is not None and link.is_symlink():
        link.unlink(missing_ok=True)


def read_available(fd: int, timeout_s: float = 0.0) -> bytes:
    """Everything readable on ``fd`` now (waiting at most ``timeout_s`` for the first byte)."""
    chunks = []
    wait = timeout_s
    while select.select([fd], [], [], wait)[0]:
        try:
            data = os.read(fd, 4096)
        except BlockingIOError:
            break
        if not data:
            break
        chunks.append(data)
        wait = 0.0
    return b"".join(chunks)


class PtyPort:
    """The pty (master: this end; slave: the host's), and its link.

    Parameters
    ----------
    link : path, optional
        A symlink to the slave, made again at every :meth:`open`.
    """

    def __init__(self, link: str | Path | None = None) -> None:
        self.link = Path(link) if link is not None else None
        self.master: int | None = None
        self.slave: int | None = None
        self.slave_name: str | None = None

    @property
    def is_open(self) -> bool:
        return self.master is not None

    def open(self) -> str:
        """Create the pty (and its link); returns the slave's device path."""
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line editing: a raw byte pipe like a UART
        os.set_blocking(master, False)
        self.master, self.slave = master, slave
        self.slave_name = os.ttyname(slave)
        if self.link is not None:
            publish_link(self.link, self.slave_name)
        return self.slave_name

    def close(self) -> None:
        """Close the pty (the host's open port hangs up) and remove the link."""
        remove_link(self.link)
        for fd in (self.master, self.slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self.slave = None

    @property
    def port(self) -> str:
        """Where the host opens the port: the link if there is one, else the slave device."""
        if self.link is not None:
            return str(self.link)
        if self.slave_name is None:
            raise RuntimeError("open_port() first")
        return self.slave_name

    def read(self) -> bytes:
        """Everything the host has written so far (b'' when closed or nobody has the slave open)."""
        if self.master is None:
            return b""
        chunks = []
        while True:
            try:
                data = os.read(self.master, 4096)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno == errno.EIO:  # no one has the slave open
                    break
                raise
            if not data:
                break
            chunks.append(data)
        return b"".join(chunks)

    def write(self, wire: bytes) -> int:
        """Write ``wire`` without waiting; the bytes taken (0: no room, or nobody has the slave open)."""
        try:
            return os.write(self.master, wire)
        except BlockingIOError:
            return 0
        except OSError as exc:
            if exc.errno == errno.EIO:
                return 0
            raise
