"""The firmware's identity: what it says it is, and whether the host takes it (no ROS).

The Arduino sends an :class:`~hipwalk_driver.core.codec.IdentityFrame` at boot
and whenever the host asks (:class:`~hipwalk_driver.core.codec.IdentifyFrame`):
its protocol version, board (MCU), leg count and build identity, a hash of
the sketch's sources and build flags that ``firmware/Makefile`` computes and
writes to ``<build>/<board>/hipwalk_build_id.h`` (docs/PROTOCOL.md,
"Identity"). The host checks it before anything else is sent
(:class:`hipwalk_driver.core.link.SerialLink`, the ``flash`` tool): another
protocol version is always refused; a build, board or leg count is refused
when the host was told which one it expects.
"""
from __future__ import annotations

import re
from pathlib import Path

from hipwalk_driver.core import codec

#: Hex digits of a build identity (64 bits).
BUILD_ID_DIGITS = 16
#: Where firmware/Makefile writes a board's build identity, below its build folder.
BUILD_ID_HEADER = "hipwalk_build_id.h"
_DEFINE = re.compile(r"#define\s+HIPWALK_BUILD_ID\s+0x([0-9a-fA-F]{16})ULL")


def format_build_id(build_id: int) -> str:
    """A build identity as its 16 hex digits (as the Makefile and the vectors write it)."""
    return f"{build_id:0{BUILD_ID_DIGITS}x}"


def parse_build_id(text: str) -> int | None:
    """The build identity of ``text`` (16 hex digits), or None for '' (any build).

    Raises
    ------
    ValueError
        If ``text`` is neither '' nor 16 hex digits.
    """
    if text == "":
        return None
    if not re.fullmatch(r"[0-9a-fA-F]{16}", text):
        raise ValueError(f"a build identity is {BUILD_ID_DIGITS} hex digits, got {text!r}")
    return int(text, 16)


def read_build_id(board_build: str | Path) -> int:
    """The build identity firmware/Makefile wrote for one board's build folder.

    Parameters
    ----------
    board_build : path
        ``<build>/<board>`` (e.g. build/firmware/uno), where ``make avr-<board>`` built.

    Raises
    ------
    FileNotFoundError, ValueError
        No identity written there (not built), or not in the Makefile's form.
    """
    path = Path(board_build) / BUILD_ID_HEADER
    match = _DEFINE.search(path.read_text(encoding="utf-8"))
    if match is None:
        raise ValueError(f"{path} does not define HIPWALK_BUILD_ID as 16 hex digits")
    return int(match.group(1), 16)


def describe(identity: codec.IdentityFrame) -> str:
    """One line: protocol version, board, legs, build identity."""
    board = codec.BOARD_NAMES.get(identity.board, f"board {identity.board}")
    return (f"protocol version {identity.version}, {board}, {identity.n_legs} leg(s), build "
            f"{format_build_id(identity.build_id)}")


def refusal(identity: codec.IdentityFrame, n_legs: int | None = None,
            build_id: int | None = None, board: int | None = None) -> str:
    """Why the host must not talk to this firmware ('' if it may).

    Parameters
    ----------
    identity : IdentityFrame
        What the firmware said.
    n_legs, build_id, board : int, optional
        What the host expects; None: not checked. The protocol version is
        always checked against :data:`hipwalk_driver.core.codec.PROTOCOL_VERSION`.

    Returns
    -------
    str
        '' or one line naming what differs and what the host needs.
    """
    if identity.version != codec.PROTOCOL_VERSION:
        return (f"the firmware speaks protocol version {identity.version}, this host needs "
                f"version {codec.PROTOCOL_VERSION}")
    if board is not None and identity.board != board:
        return (f"the firmware was built for {codec.BOARD_NAMES.get(identity.board, identity.board)}"
                f", expected {codec.BOARD_NAMES.get(board, board)}")
    if n_legs is not None and identity.n_legs != n_legs:
        return f"the firmware was built for {identity.n_legs} leg(s), this host serves {n_legs}"
    if build_id is not None and identity.build_id != build_id:
        return (f"the firmware is build {format_build_id(identity.build_id)}, expected build "
                f"{format_build_id(build_id)}")
    return ""
