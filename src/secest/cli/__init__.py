"""The ``secest`` command line: parse, call the library, write results, print.

One module per command group registers its subcommands (``add_commands``) and runs them
(``cmd_<name>(args) -> int``): :mod:`.model` (analyze, design), :mod:`.experiments` (run,
reproduce, sweep), :mod:`.telemetry` (estimate, replay); :mod:`._common` holds the parsers.
Errors a user can cause (bad values: ``InputError``; files that cannot be read or written:
``OSError``; a request too large for the memory: ``MemoryError``) print one line
``secest: error: …`` and exit 2. Anything else is a bug of secest:
one line ``secest: internal error: <type>: <message> (run with --debug for the traceback)``
and exit 3. ``--debug`` (before or after the command) lets every exception propagate, with its
traceback.
"""

from __future__ import annotations

import os
import sys
import tomllib
from collections.abc import Sequence

from .. import __version__
from .._validation import InputError
from . import experiments, model, telemetry
from ._common import DEBUG_HELP, CommandParser, Parser, UsageError
from .model import format_design, format_report

__all__ = ["EXIT_INTERNAL", "EXIT_INTERRUPTED", "EXIT_USAGE", "format_design", "format_report",
           "main"]

#: Exit codes: 0 success, 1 a command's own "did not succeed" (e.g. a failed design), 2 a user
#: error (bad arguments, values or files), 3 an internal error (a bug: please report it), 130
#: interrupted.
EXIT_USAGE = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130


def build_parser() -> Parser:
    """The ``secest`` parser with every subcommand."""
    parser = Parser(prog="secest",
                    description="Secure state estimation under sparse sensor attacks.")
    parser.add_argument("--version", action="version", version=f"secest {__version__}")
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=CommandParser)
    for group in (model, experiments, telemetry):
        group.add_commands(sub)
    return parser


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _file_error_text(err: OSError) -> str:
    """``<file>: <reason>`` for an OSError (its ``str`` carries ``[Errno n]`` and quotes)."""
    reason = err.strerror or str(err) or type(err).__name__
    return f"{err.filename}: {reason}" if err.filename is not None else reason


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``secest`` command; returns the exit code.

    Returns
    -------
    int
        ``EXIT_USAGE`` (2) for a user error (bad arguments, ``InputError``, a file that cannot
        be read or written, a problem too large for the memory), ``EXIT_INTERNAL`` (3) for
        anything else, which is a bug: one line names the exception; ``--debug`` re-raises it
        with its traceback instead.
    """
    parser = build_parser()
    debug = False
    try:
        args = parser.parse_args(argv)
        debug = args.debug
        return args.func(args)
    except UsageError as err:
        print(f"{err} (see 'secest --help')", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        # the reader (e.g. `| head`) went away: not an error of ours; keep Python from complaining
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        if debug:
            raise
        print("secest: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (InputError, tomllib.TOMLDecodeError) as err:
        if debug:
            raise
        print(f"secest: error: {_one_line(str(err))}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:
        if debug:
            raise
        print(f"secest: error: {_one_line(_file_error_text(err))}", file=sys.stderr)
        return EXIT_USAGE
    except MemoryError as err:
        # what was asked for does not fit (a window of 10^5 steps): the request, not a bug
        if debug:
            raise
        print(f"secest: error: out of memory ({_one_line(str(err)) or 'MemoryError'}); "
              "expected a smaller problem (a shorter --horizon or fewer sensors or steps)",
              file=sys.stderr)
        return EXIT_USAGE
    except Exception as err:
        if debug:
            raise
        print(
            f"secest: internal error: {type(err).__name__}: {_one_line(str(err))} "
            "(run with --debug for the traceback)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


