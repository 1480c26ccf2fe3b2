"""What every ``secest`` subcommand shares: argparse that reports errors on one line, the
global ``--debug`` flag accepted after the command name, and the checks of common options."""

from __future__ import annotations

import argparse

from .._validation import InputError
from ..io import as_folder

DEBUG_HELP = "on any error, show the full traceback instead of one line"

NO_MATPLOTLIB = ("secest: note: matplotlib is not installed (pip install 'secest[plots]'); "
                 "no PNG written")


class UsageError(Exception):
    """A command line that does not parse (printed with a pointer to ``secest --help``)."""


class Parser(argparse.ArgumentParser):
    """argparse that reports errors on one line."""

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")


class CommandParser(Parser):
    """The parser of a subcommand: also takes the global ``--debug`` after the command name.

    SUPPRESS keeps a subcommand from resetting a ``--debug`` given before the command.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                          help=DEBUG_HELP)


def check_seed(seed: int | None) -> None:
    """``--seed``, when given, is >= 0."""
    if seed is not None and seed < 0:
        raise InputError(f"--seed must be >= 0; got {seed}")


def check_out(out: str | None) -> None:
    """``--out``, when given, is a folder or a new path (checked before the run, not after)."""
    if out is not None:
        as_folder(out, "--out")


def check_workers(workers: int) -> None:
    """``--workers`` is >= 0."""
    if workers < 0:
        raise InputError(f"--workers must be >= 0; got {workers}")
