"""Where a bag goes: its default folder name, and a folder refused before the run. No ROS in here."""
from __future__ import annotations

import datetime as _dt
import os
import tempfile
from pathlib import Path

from hipwalk_bringup.ros.bag_topics import leg_names


class TargetError(ValueError):
    """The bag folder cannot be created (one-line reason)."""


def bag_name(gait: str, n_legs: int, when: _dt.datetime | None = None) -> str:
    """Default bag folder name: date and time, gait, leg count (``2026-03-01_14-05-09_average_1leg``)."""
    leg_names(n_legs)  # validates
    when = _dt.datetime.now() if when is None else when
    return f"{when:%Y-%m-%d_%H-%M-%S}_{gait}_{n_legs}leg"


def check_target(bag_path: str | Path) -> Path:
    """Refuse a bag folder that exists or cannot be created, with the reason.

    Creates the parent folder if needed and proves it writable by creating
    (and removing) a file in it, so a read-only file system or a parent that
    is a file is found before the run, not after it.

    Raises
    ------
    TargetError
        One line: what is wrong with ``bag_path``.
    """
    path = Path(bag_path)
    if path.exists() or path.is_symlink():
        raise TargetError(f"bag folder {path} exists already (a bag is never overwritten): "
                          "choose another name or remove it")
    parent = path.parent
    if parent.exists() and not parent.is_dir():
        raise TargetError(f"cannot write bag {path}: {parent} is not a folder")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TargetError(f"cannot create {parent}: {exc.strerror or exc}") from None
    if not parent.is_dir():
        raise TargetError(f"cannot write bag {path}: {parent} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".hipwalk-write-test-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise TargetError(f"cannot write in {parent}: {exc.strerror or exc}") from None
    return path
