"""Command lines of every hipwalk tool: a refused argument is one line, exit code 2."""
from __future__ import annotations

import argparse
import signal
from pathlib import Path
from typing import Any, NoReturn


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser, but an error is one line on stderr (no usage block) and exit code 2.

    The usage is what ``--help`` is for; a script or a person reading the
    error gets the reason alone, as from every other refusal of these tools.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def interrupt_on_stop_signals() -> None:
    """Ctrl-C (SIGINT) and SIGTERM raise ``KeyboardInterrupt`` in the main thread.

    Set explicitly, because Python installs its SIGINT handler only when the
    signal is not ignored at start, and a background job of a non-interactive
    shell (``tool &`` in a script, a CI runner) starts with SIGINT ignored: a
    tool that must make the valves safe on Ctrl-C would then never hear it.
    """
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)


def set_overrides(items: list[str], controller: str | None = None) -> dict[str, Any]:
    """The ``--set SECTION.KEY=VALUE`` arguments as dotted keys to values (parsed as YAML),
    and a ``--controller`` (``trajectory.controller``, winning over ``--set``) if given.

    Raises
    ------
    ValueError
        One line naming the item that does not parse.
    """
    import yaml

    overrides: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set expects SECTION.KEY=VALUE, got {item!r}")
        try:
            overrides[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ValueError(f"--set {key.strip()}: cannot parse value {text!r}") from None
    if controller is not None:
        overrides["trajectory.controller"] = controller
    return overrides


def output_folder(path: str) -> Path:
    """``path`` as a folder that exists (created with its parents), or ValueError (one line)."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create output folder {folder}: {exc.strerror}") from None
    return folder


def first_line(exc: BaseException) -> str:
    """An exception's reason as one line (its first; the type's name if it has no text)."""
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
