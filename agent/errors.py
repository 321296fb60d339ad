"""The errors every layer raises and the CLI reports as one line with exit status 2.

At the bottom of the layering (agent <- transport <- world <- tools <- deploy) so that no
folder copies them; light (argparse only)."""

from __future__ import annotations

import argparse
import re


class ModelError(ValueError):
    """A model input (strategy code, rate, radius) that cannot be used."""


class UsageError(ValueError):
    """Bad command-line input: reported as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error (exit status 2) instead of the usage block.

    >>> import contextlib, io
    >>> p = Parser(prog="pherocom demo")
    >>> _ = p.add_argument("--robots", type=int)
    >>> err = io.StringIO()
    >>> with contextlib.redirect_stderr(err):
    ...     try:
    ...         p.parse_args(["--robots", "abc"])
    ...     except SystemExit as e:
    ...         print(e.code)
    2
    >>> err.getvalue()
    "pherocom demo: error: argument --robots: invalid int value: 'abc' (see pherocom demo --help)\\n"
    """

    def error(self, message: str):
        message = re.sub(r", '_\w+'", "", message)  # internal commands (_world, _robot) are not for users
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


