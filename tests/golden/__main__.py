"""Regenerate or check the golden results: ``python -m tests.golden --write`` (``make golden``).

    python -m tests.golden --write                  # recompute both and pin them
    python -m tests.golden --write --only sweep     # one of them (reproduce | sweep | design)
    python -m tests.golden --check                  # recompute, print what moved, exit 1 if any

Runs ``secest reproduce`` (full, shipped seeds), ``secest sweep examples/sweep_quick.toml`` (in a
temporary folder) and the design table's three designs; a few minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from . import (
    SWEEP_QUICK,
    compare,
    design_table_figures,
    load,
    pin,
    reproduce_figures,
    run_sweep,
    write,
)


def run_reproduce(out: Path) -> dict:
    from secest.experiments.reproduce import reproduce

    return reproduce_figures(reproduce(out, draws=1,  # the seed's draw: all that is pinned
                                       progress=lambda m: print(f"  {m}", file=sys.stderr)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.golden", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true", help="recompute and pin")
    mode.add_argument("--check", action="store_true", help="recompute and compare, write nothing")
    ap.add_argument("--only", choices=("reproduce", "sweep", "design"), help="one of the files")
    ap.add_argument("--workers", type=int, default=2, help="sweep worker processes")
    args = ap.parse_args(argv)
    names = [args.only] if args.only else ["reproduce", "sweep", "design"]
    moved = 0
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            print(f"computing {name} ...", file=sys.stderr)
            if name == "reproduce":
                key, figures = "reproduce", run_reproduce(Path(tmp) / "reproduce")
            elif name == "sweep":
                key, figures = "sweep_quick", run_sweep(SWEEP_QUICK, Path(tmp) / "sweep",
                                                        args.workers)
            else:
                key, figures = "design_table", design_table_figures()
            if args.write:
                print(f"wrote {write(key, pin(figures))}")
                continue
            diffs = compare(figures, load(key))
            moved += len(diffs)
            print(f"{key}: {len(diffs)} figure(s) moved")
            for d in diffs:
                print(f"  {d}")
    return 1 if moved else 0


if __name__ == "__main__":
    sys.exit(main())
