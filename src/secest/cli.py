"""The ``secest`` command line: parse, call the library, write results, print.

Every subcommand is a function ``_cmd_<name>(args) -> int`` registered in ``_build_parser``.
Errors a user can cause (bad files, bad values) print one line ``secest: error: …`` and exit 2;
no traceback reaches the terminal.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

from . import __version__
from ._validation import InputError
from .analysis import CorrectabilityReport, analyze
from .io import load_model

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors on one line."""

    def error(self, message: str):  # type: ignore[override]
        raise _UsageError(f"{self.prog}: {message}")


class _UsageError(Exception):
    pass


def format_report(report: CorrectabilityReport, names: Sequence[str] | None = None) -> str:
    """A readable table of an analysis report."""
    lines = [f"{'#':>3}  {'eigenvalue':>22}  {'support':>7}  {'margin':>8}"]
    for i, (lam, s, m) in enumerate(
        zip(report.eigenvalues, report.supports, report.margins, strict=True)
    ):
        ev = f"{lam.real:.6g}" if abs(lam.imag) < 1e-12 else f"{lam.real:.5g}{lam.imag:+.5g}j"
        lines.append(f"{i:>3}  {ev:>22}  {s:>4}/{report.n_sensors:<2}  {m:>8.4f}")
    q = report.max_correctable
    lines.append("")
    lines.append(f"sensors (p):              {report.n_sensors}" + (f"  {', '.join(names)}" if names else ""))
    lines.append(f"theorem 1 applies:        {'yes' if report.theorem_applies else 'no'}")
    lines.append(
        "max correctable q:        "
        + (str(q) if q is not None else f"unknown (eigenvector bound {report.upper_bound})")
    )
    lines.append(f"smallest margin:          {float(np.min(report.margins)):.4f}")
    lines.append(
        f"horizon T for q={report.q}:"
        + " " * max(1, 9 - len(str(report.q)))
        + (str(report.horizon) if report.horizon is not None else "none")
    )
    for reason in report.reasons:
        lines.append(f"note: {reason}")
    return "\n".join(lines)


def _cmd_analyze(args: argparse.Namespace) -> int:
    system = load_model(args.model)
    report = analyze(system, q=args.q)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(format_report(report, system.sensor_names))
    return 0


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="secest", description="Secure state estimation under sparse sensor attacks.")
    parser.add_argument("--version", action="version", version=f"secest {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("analyze", help="eigenvector test: supports, correctable q, horizon")
    p.add_argument("model", help="model file (TOML with A, C, optional B, dt, sensors)")
    p.add_argument("--q", type=int, default=None, help="attacked sensors per step for the horizon")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_cmd_analyze)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``secest`` command; returns the exit code."""
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except _UsageError as err:
        print(f"{err} (see 'secest --help')", file=sys.stderr)
        return EXIT_USAGE
    except (InputError, ValueError, OSError) as err:
        print(f"secest: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("secest: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
