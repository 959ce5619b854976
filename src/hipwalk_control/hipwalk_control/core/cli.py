"""Command lines of every hipwalk tool: a refused argument is one line, exit code 2."""
from __future__ import annotations

import argparse
from typing import NoReturn


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser, but an error is one line on stderr (no usage block) and exit code 2.

    The usage is what ``--help`` is for; a script or a person reading the
    error gets the reason alone, as from every other refusal of these tools.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")
