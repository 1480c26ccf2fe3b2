"""``python -m bench.ab_step --old <checkout>/src``: the Python a compiled streaming update
spends around its one compiled call, this checkout against another, interleaved.

Two worker processes, one importing ``secest`` from this checkout's ``src`` and one from
``--old``'s (both running this file), stream the same windows: ``method="fast"`` on two of
``make bench``'s T = 46 random systems (n = 10, p = 5, q = 2), and ``method="l0"`` on the
quadrotor with the secure gain (1 cm noise, ``tol`` = 4 cm, as ``bench.bench_l0``) and on a
random system (q = 2). On each window where the compiled step answered (path ``fast-*`` or
``l0-guess``) a worker times, in thread CPU time, the compiled call alone
(``step._run(*step._args, y, *buffers)``), the whole ``StreamingDecoder.update(y)``, and
the update with a read of its result's ``x_end`` (what a caller reads first: a packed result
is filled then), the step's packed state restored (untimed) before each, the order
alternating; the Python part is the difference to the call, per window. The driver asks the
workers for a round in turn (the order alternating), so a loaded machine slows both alike; it
prints per case and checkout the medians of the call, the update and the Python parts over
every window and round, and the ratios of the Python parts' medians (this checkout / the
other).

    git worktree add --detach ../base <commit>
    .venv/bin/python -m bench.ab_step --old ../base/src [--rounds 6] [--windows 150]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ANSWERED = ("fast-predict", "fast-simplex", "l0-guess")


def _cases(windows: int) -> list[tuple]:
    """(name, StreamingDecoder, rows) per case: the stream warmed up, rows its next windows'."""
    import secest

    from .__main__ import attacked_stream, random_system
    from .bench_l0 import NOISE, _quad_stream
    from .bench_streaming import bench_streams

    cases = []
    for i, (system, Ys) in enumerate(bench_streams()[:2]):
        cases.append((f"fast, random system {i}", secest.StreamingDecoder(system, 46), Ys))
    quad = _quad_stream(np.random.default_rng(0), windows + 60)
    if quad is not None:
        name, system, T, q, _, Yn = quad
        s = secest.StreamingDecoder(system, T, method="l0", q=q, tol=4 * NOISE)
        cases.append((f"l0, {name.split(',')[0]}, q={q}, 1 cm", s, Yn))
    rng = np.random.default_rng(1)
    system = random_system(rng)
    Ys = attacked_stream(rng, system, windows + 46 + 60, 2)
    cases.append(("l0, random n=10 p=5 q=2", secest.StreamingDecoder(system, 46, method="l0",
                                                                      q=2), Ys))
    out = []
    for name, s, Ys in cases:
        T = s.horizon
        for y in Ys[: T + 50]:
            s.update(y)
        out.append((name, s, Ys[T + 50 : T + 50 + windows]))
    return out


def _snapshots(s, rows) -> list:
    """The step's packed state before each row (walking the stream through them once)."""
    from .bench_l0 import state_buffers

    sf, si = state_buffers(s._step)
    snaps = []
    for y in rows:
        snaps.append((sf.copy(), si.copy()))
        s.update(y)
    return snaps


def _round(s, rows, snaps, flip: bool) -> tuple[list, list]:
    """Per answered window: (call ns, update ns, update and read ns)."""
    from .bench_l0 import call_buffers, state_buffers

    tt = time.thread_time_ns
    step = s._step
    bf, bi = state_buffers(step)
    n, m = s.system.n_states, s.window_rows.size
    bufs = call_buffers(step, n, m)
    calls, updates, reads = [], [], []
    order = ("call", "update", "read")
    for i, (y, (sf, si)) in enumerate(zip(rows, snaps, strict=True)):
        t = {}
        for part in (order if (i % 2) ^ flip else order[::-1]):
            bf[:] = sf
            bi[:] = si
            if part == "call":
                t0 = tt()
                step._run(*step._args, y, *bufs)
                t[part] = tt() - t0
            elif part == "update":
                t0 = tt()
                res = s.update(y)
                t[part] = tt() - t0
            else:  # the update and a read of its x_end (a packed result is filled by it)
                t0 = tt()
                _ = s.update(y).x_end
                t[part] = tt() - t0
        if res.path in ANSWERED:
            calls.append(t["call"])
            updates.append(t["update"])
            reads.append(t["read"])
    return calls, updates, reads


def worker(windows: int) -> None:
    cases = _cases(windows)
    snaps = [_snapshots(s, rows) for _, s, rows in cases]
    for (_, s, rows), sn in zip(cases, snaps, strict=True):  # a warm-up round (untimed)
        _round(s, rows, sn, False)
    print(json.dumps([name for name, _, _ in cases]), flush=True)
    for k, line in enumerate(sys.stdin):
        if line.strip() != "run":
            break
        res = {name: _round(s, rows, sn, bool(k % 2))
               for (name, s, rows), sn in zip(cases, snaps, strict=True)}
        print(json.dumps(res), flush=True)


def _spawn(src: Path, windows: int) -> subprocess.Popen:
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(src), str(root)]))
    return subprocess.Popen([sys.executable, "-m", "bench.ab_step", "--worker", "--windows",
                             str(windows)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, env=env, cwd=root)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.ab_step",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", type=Path, help="the other checkout's src directory")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--windows", type=int, default=150)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.windows)
        return 0
    if args.old is None:
        ap.error("--old is required")
    new_src = Path(__file__).resolve().parents[1] / "src"
    procs = {"this": _spawn(new_src, args.windows), "old": _spawn(args.old.resolve(),
                                                                 args.windows)}
    names = {k: json.loads(p.stdout.readline()) for k, p in procs.items()}
    assert names["this"] == names["old"], names
    data = {k: {c: ([], [], []) for c in names[k]} for k in procs}
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for r in range(args.rounds):
        for k in (("this", "old") if r % 2 == 0 else ("old", "this")):
            procs[k].stdin.write("run\n")
            procs[k].stdin.flush()
            for c, got in json.loads(procs[k].stdout.readline()).items():
                for into, new in zip(data[k][c], got, strict=True):
                    into.extend(new)
    for p in procs.values():
        p.stdin.close()
        p.wait()
    print(f"thread CPU µs, medians over {args.rounds} rounds × the answered windows of "
          f"{args.windows}")
    for c in names["this"]:
        py = {}
        for k in ("old", "this"):
            calls, ups, reads = (np.array(a, dtype=float) / 1e3 for a in data[k][c])
            py[k] = float(np.median(ups - calls)), float(np.median(reads - calls))
            print(f"  {c:36s} {k:4s}: call {np.median(calls):6.1f}  update "
                  f"{np.median(ups):6.1f}  Python (update − call) {py[k][0]:5.1f}, with a "
                  f"read of x_end {py[k][1]:5.1f}  ({len(calls)} windows × rounds)")
        print(f"  {'':36s} Python part this / old: {py['this'][0] / py['old'][0]:.2f}, with "
              f"the read {py['this'][1] / py['old'][1]:.2f}")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
