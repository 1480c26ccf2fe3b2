"""``python -m bench.bench_filter_step``: what ``SecureKalmanFilter.step`` adds to its decode,
robust to load, with the compiled filter step and the numpy one side by side.

The streams of ``make bench``'s T = 46 case (5 random systems, n = 10, p = 5, q = 2, 200 windows
each; :func:`bench.bench_streaming.bench_streams`) and the quadrotor with the secure gain (1 000
windows). One process times, each over the whole stream from its start, in turn: a
``StreamingDecoder.update`` (the decode), the filter's ``step`` with its own decoder (what
``make bench`` times) with the compiled filter step and with the numpy one, and the same two
filters' ``step(y, decoded=res)`` fed each row's decode (the filter's own work alone). The five
passes are repeated ``--repeats`` times, interleaved, and every row keeps its best time over the
repeats (a wait for a core lands in one repeat, not all); the figures are medians over the rows.
The filters are ``make bench``'s (``SecureKalmanFilter(system, 1e-6 I, 1e-6 I, T)``: method
``fast``, drop-flagged, the gate, the start from the first window).

    .venv/bin/python -m bench.bench_filter_step [--repeats 5] [--only random|quadrotor] [--T 100]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import secest

from .__main__ import attacked_stream, quadrotor_case
from .bench_streaming import T_RANDOM, bench_streams

LABELS = ("decode (StreamingDecoder.update)", "step, compiled filter", "step, numpy filter",
          "step fed its decode, compiled", "step fed its decode, numpy")


def _filter(system, T, engine):
    n, p = system.n_states, system.n_sensors
    kf = secest.SecureKalmanFilter(system, 1e-6 * np.eye(n), 1e-6 * np.eye(p), T)
    if engine == "numpy":
        kf.kf._kernel = None  # the reference path (what runs without numba)
    return kf


def time_rows(system, T, Ys, repeats):
    """Best-of-``repeats`` µs per row for each of :data:`LABELS` (rows from the first full
    window on), and whether the compiled filter step ran."""
    stream = secest.StreamingDecoder(system, T)
    decoded = [stream.update(y) for y in Ys]  # the decodes the fed filters get
    own = [_filter(system, T, e) for e in ("compiled", "numpy")]
    fed = [_filter(system, T, e) for e in ("compiled", "numpy")]
    compiled = own[0].kf._kernel is not None
    runs = [(stream.reset, lambda y, res: stream.update(y))]
    runs += [(f.reset, lambda y, res, f=f: f.step(y)) for f in own]
    runs += [(f.reset, lambda y, res, f=f: f.step(y, decoded=res)) for f in fed]
    for _, call in runs:  # warm-up: compilation, caches
        for y, res in zip(Ys[: T + 2], decoded, strict=False):
            call(y, res)
    best = np.full((len(LABELS), len(Ys)), np.inf)
    clock = time.perf_counter_ns
    for _ in range(repeats):
        for row, (reset, call) in zip(best, runs, strict=True):  # one whole pass each, in turn
            reset()
            for k, (y, res) in enumerate(zip(Ys, decoded, strict=True)):
                t0 = clock()
                call(y, res)
                t = clock() - t0
                if t < row[k]:
                    row[k] = t
    return best[:, T - 1 :] / 1e3, compiled


def report(name, best, compiled) -> None:
    med = np.median(best, axis=1)
    print(f"\n{name}: {best.shape[1]} rows, medians of each row's best time")
    for label, m in zip(LABELS, med, strict=True):
        print(f"  {label:34s} {m:7.1f} µs")
    engine = "compiled" if compiled else "numpy (numba not installed: both rows numpy)"
    print(f"  step − decode: {med[1] - med[0]:.1f} µs with the {engine} filter step, "
          f"{med[2] - med[0]:.1f} µs with the numpy one (target ≤ 15 µs)")


def cases(only, T=T_RANDOM):
    """``(label, [(system, T, Ys), ...])`` of the streams timed (those of
    ``bench.bench_streaming``; the random systems' at window length ``T``)."""
    if only != "quadrotor":
        yield f"random systems T={T}", [(s, T, Ys) for s, Ys in bench_streams(T=T)]
    if only == "random":
        return
    case = quadrotor_case()
    if case is None:
        print("quadrotor: secest.models.quadrotor not available")
        return
    name, system, T, _ = case
    q = secest.analyze(system).max_correctable or 1
    yield f"{name} T={T}", [(system, T, attacked_stream(np.random.default_rng(5), system,
                                                         1000 + T - 1, q))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_filter_step",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5,
                    help="passes over each stream (every row keeps its best time)")
    ap.add_argument("--only", choices=("random", "quadrotor"), help="one of the two cases")
    ap.add_argument("--T", type=int, choices=(16, 46, 100), default=T_RANDOM,
                    help="the random systems' window length (make bench's cases)")
    args = ap.parse_args(argv)
    print("load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
          + f"; best of {args.repeats} repeats per row")
    for label, streams in cases(args.only, args.T):
        runs = [time_rows(system, T, Ys, args.repeats) for system, T, Ys in streams]
        report(label, np.concatenate([b for b, _ in runs], axis=1), runs[0][1])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
