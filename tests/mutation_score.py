"""Mutation score per module from mutmut's last run: ``python -m tests.mutation_score``.

Reads the results mutmut keeps under ``mutants/`` (run ``make mutate`` first) and prints, per
source file, killed / checked mutants and the score; survivors are listed by name
(``mutmut show <name>`` gives the diff). See docs/testing.md.
"""

from __future__ import annotations

import sys
from collections import Counter


def main() -> int:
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
