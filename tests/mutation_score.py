"""Mutation score per module from mutmut's last run: ``python -m tests.mutation_score``.

Reads the results mutmut keeps under ``mutants/`` (run ``make mutate`` first) and prints, per
source file, killed / checked mutants and the score; survivors are listed by name
(``mutmut show <name>`` gives the diff). ``python -m tests.mutation_score --log FILE`` counts
the verdicts of a saved ``mutmut run`` output instead. See docs/testing.md.
"""

from __future__ import annotations

import sys
from collections import Counter

#: mutmut's verdict marks at the start of each result line of ``mutmut run``'s output
_MARKS = {"🎉": "killed", "⏰": "timeout", "🙁": "survived", "🫥": "no tests",
          "🤔": "suspicious", "🔇": "skipped", "🧙": "caught by type check"}


def score_log(path: str) -> int:
    """Per-module counts from a saved ``mutmut run`` output (``make mutate > log``): mutmut
    resets its stored results when sources or tests change, the log keeps the run's verdicts."""
    counts: dict[str, Counter] = {}
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            mark, _, name = line.strip().partition(" ")
            if mark in _MARKS and name.startswith("secest."):
                module = name.split(".x")[0]  # secest.decoders.lad.x_polish… → secest.decoders.lad
                counts.setdefault(module, Counter())[_MARKS[mark]] += 1
    if not counts:
        print(f"no mutant verdicts in {path}")
        return 1
    for module, c in sorted(counts.items()):
        total = sum(c.values())
        killed = c["killed"] + c["timeout"] + c["caught by type check"]
        detail = ", ".join(f"{k}: {v}" for k, v in sorted(c.items()))
        print(f"{module:<40} {killed:>5} / {total:<5} {100 * killed / total:5.1f}%  {detail}")
    return 0


def main() -> int:
    if len(sys.argv) == 3 and sys.argv[1] == "--log":
        return score_log(sys.argv[2])
    try:
        from mutmut.__main__ import walk_mutatable_files
        from mutmut.mutation.data import SourceFileMutationData
        from mutmut.stats import status_by_exit_code
    except ImportError:
        print("mutmut is not installed: make mutate installs it (the 'mutate' extra)")
        return 2
    rows = []
    for path in walk_mutatable_files():
        m = SourceFileMutationData(path=path)
        m.load()
        if not m.exit_code_by_key:
            continue
        status = {k: status_by_exit_code[v] for k, v in m.exit_code_by_key.items()}
        counts = Counter(status.values())
        checked = sum(n for s, n in counts.items() if s not in ("not checked", "skipped"))
        killed = counts["killed"] + counts["timeout"] + counts["caught by type check"]
        survivors = sorted(k for k, s in status.items() if s in ("survived", "no tests"))
        rows.append((str(path), killed, checked, counts, survivors))
    if not rows:
        print('no mutation results: run "make mutate" first')
        return 1
    print(f"{'module':<44} {'killed':>7} {'checked':>8} {'score':>7}  other")
    for path, killed, checked, counts, _ in rows:
        score = f"{100 * killed / checked:.1f}%" if checked else "-"
        other = ", ".join(f"{s}: {n}" for s, n in sorted(counts.items()) if s != "killed")
        print(f"{path:<44} {killed:>7} {checked:>8} {score:>7}  {other}")
    for *_, survivors in rows:
        for name in survivors:
            print(f"  survived: {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
