"""``python -m bench.bench_streaming``: the streaming l1 update's percentiles, robust to load, and
what makes its tail.

The streams of ``make bench``'s T = 46 case (the same seed and draws: 5 random systems, n = 10,
p = 5, q = 2, 200 windows each) and the quadrotor with the secure gain (1 000 windows). Each
stream is run ``--repeats`` times from its start (after a warm-up) and every window keeps its
best time over the repeats: a wait for a core on a loaded machine lands in one repeat, not in
all, so the percentiles are the decoder's own (a quiet ``make bench`` gives the wall-time
figures). The warm-started highspy LAD dual runs the same windows the same way, so the ratio
of medians is side by side. Then the tail's make-up: the windows by path (their median time and
the dual simplex's pivots), the windows above the p99 by path, and the simplex windows whose
optimum fits more than n rows exactly (a prediction whose witness the search missed: they
should be none).

For an A/B of two checkouts, run it under each (``PYTHONPATH=<other>/src``) alternately.

    .venv/bin/python -m bench.bench_streaming [--repeats 3] [--only random|quadrotor]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import secest

from .__main__ import (
    attacked_stream,
    highspy_warm,
    quadrotor_case,
    random_system,
    sliding_windows,
)

T_RANDOM = 46
PER_SYSTEM = 200


def bench_streams(seed: int = 2016, T: int = T_RANDOM) -> list[tuple]:
    """``make bench``'s streams of its random-systems case at ``T`` (46 or 100): its rng draws
    the cases before it (T = 16, then 46) first, then these (``(system, Ys)`` pairs, one per
    system)."""
    if T not in (16, 46, 100):
        raise ValueError(f"T must be one of make bench's window lengths 16, 46, 100; got {T}")
    rng = np.random.default_rng(seed)
    for before in (16, 46)[: (16, 46, 100).index(T)]:
        for system in [random_system(rng) for _ in range(5)]:
            attacked_stream(rng, system, PER_SYSTEM + before - 1, 2)
    systems = [random_system(rng) for _ in range(5)]
    return [(s, attacked_stream(rng, s, PER_SYSTEM + T - 1, 2)) for s in systems]


def time_stream(system, T, Ys, repeats):
    """Best-of-``repeats`` µs per update, the paths and the kernel's (code, pivots, zeros) per
    window (from one pass through the front end, which takes the compiled step's guesses)."""
    s = secest.StreamingDecoder(system, T)
    for y in Ys[: T + 2]:
        s.update(y)
    best = np.full(len(Ys) - T + 1, np.inf)
    paths = []
    for rep in range(repeats):
        s.reset()
        for y in Ys[: T - 1]:
            s.update(y)
        for i, y in enumerate(Ys[T - 1 :]):
            t0 = time.perf_counter_ns()
            r = s.update(y)
            r.x0  # noqa: B018 -- read, as a caller does (a stepped answer's fields are made then)
            best[i] = min(best[i], time.perf_counter_ns() - t0)
            if rep == 0:
                paths.append(r.path)
    kernel = []
    k = getattr(s.decoder.full, "_k", None)
    if k is not None:
        orig = k.window_kernel

        def capture(*a):
            out = orig(*a)
            kernel.append(out)
            return out

        front = secest.StreamingDecoder(system, T)
        front._step = None  # the front end: one Python-level kernel call a window
        k.window_kernel = capture
        try:
            for y in Ys:
                before = len(kernel)
                if front.update(y) is not None and len(kernel) == before:
                    kernel.append((-1, 0, 0))  # a window the kernel did not see
        finally:
            k.window_kernel = orig
    return best / 1e3, np.array(paths), kernel


def highspy_best(system, T, Ys, repeats):
    W = sliding_windows(Ys, T)
    best = None
    for _ in range(repeats):
        out = highspy_warm(system, T, W)
        if out is None:
            return None
        best = out[1] if best is None else np.minimum(best, out[1])
    return best


def report(name, t, paths, kernel, t_hs, n):
    p50, p99 = np.median(t), np.percentile(t, 99)
    line = (f"{name}: {len(t)} windows  p50 {p50:.1f} µs  p95 {np.percentile(t, 95):.1f}  "
            f"p99 {p99:.1f}  max {t.max():.1f}  p99/p50 {p99 / p50:.1f}")
    if t_hs is not None:
        line += f"  | highspy warm p50 {np.median(t_hs):.0f} µs: × {np.median(t_hs) / p50:.1f}"
    print(line)
    codes = np.array([c[0] for c in kernel]) if len(kernel) == len(t) else None
    for path in sorted(set(paths)):
        sel = paths == path
        extra = ""
        if codes is not None and path == "fast-simplex":
            piv = np.array([c[1] for c in kernel])[sel]
            zeros = np.array([c[2] for c in kernel])[sel]
            extra = (f", pivots mean {piv.mean():.1f}, optimum an exact fit (> n rows) "
                     f"{int((zeros > n).sum())}")
        print(f"  {path:15s} {int(sel.sum()):5d} windows ({100 * sel.mean():4.1f}%), "
              f"median {np.median(t[sel]):6.1f} µs{extra}")
    tail = t > p99
    print("  above p99:", {p: int((paths[tail] == p).sum()) for p in sorted(set(paths[tail]))})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_streaming",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", choices=("random", "quadrotor"))
    args = ap.parse_args(argv)
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; best of {args.repeats} "
          "repeats per window")
    if args.only != "quadrotor":
        ts, ps, ks, hs = [], [], [], []
        for system, Ys in bench_streams():
            t, p, k = time_stream(system, T_RANDOM, Ys, args.repeats)
            ts.append(t), ps.append(p), ks.extend(k)
            h = highspy_best(system, T_RANDOM, Ys, args.repeats)
            if h is not None:
                hs.append(h)
        report(f"random systems T={T_RANDOM}", np.concatenate(ts), np.concatenate(ps), ks,
               np.concatenate(hs) if hs else None, 10)
    if args.only != "random":
        case = quadrotor_case()
        if case is None:
            print("quadrotor: secest.models.quadrotor not available")
            return 0
        name, system, T, _ = case
        q = secest.analyze(system).max_correctable or 1
        Ys = attacked_stream(np.random.default_rng(5), system, 1000 + T - 1, q)
        t, p, k = time_stream(system, T, Ys, args.repeats)
        report(f"{name} T={T}", t, p, k, highspy_best(system, T, Ys, args.repeats),
               system.n_states)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
