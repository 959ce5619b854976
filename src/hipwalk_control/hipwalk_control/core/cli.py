"""Command lines of every hipwalk tool: a refused argument is one line, exit code 2."""
from __future__ import annotations

import argparse
import signal
from typing import NoReturn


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
