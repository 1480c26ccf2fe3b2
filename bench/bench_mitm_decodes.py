"""``python -m bench.bench_mitm_decodes``: what decoding each window once per method saves a
``secest run mitm``, counted and timed in one process.

Two ways of running the same scenario (``run_mitm`` on the shipped ``mitm``, its seed's draw),
in turn, ``--repeats`` times each after a warm-up (numba's cache, the cached secure design):

- ``shared``: the run as it is: one ``StreamingDecoder`` per method and loop, whose results the
  SE row and every KF+SE row on that method read (``decoded=``);
- ``own``: the structure before the sharing: every KF+SE row owns its decoder
  (``make_estimators(..., own_decoders=True)``, stepped without ``decoded=``), beside the SE
  rows' decoders.

Each run counts the windows decoded per method (``SecureDecoder.solve`` and the compiled
streaming steps, fast's and l0's, as ``tests/test_walk.py`` counts them) and its CPU time
(``time.process_time``: a wait for a core is not counted). Printed: decodes per window and
method in each way, the medians, and the median of the paired ratios own / shared.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m bench.bench_mitm_decodes [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from contextlib import contextmanager

import numpy as np

from secest.decoders import SecureDecoder
from secest.decoders import fast as fast_module
from secest.decoders.l0_step import L0Step
from secest.experiments import mitm
from secest.scenarios import load_scenario


@contextmanager
def _counting(counts: Counter):
    """Count each decoded window by method while the block runs."""
    solve, step = SecureDecoder.solve, fast_module.CompiledStep.__call__
    l0_step = L0Step.__call__
    from secest.decoders import _numba_stream

    def counted_solve(self, method, *args, **kwargs):
        counts[self.method] += 1
        return solve(self, method, *args, **kwargs)

    def counted_step(self, *args, **kwargs):
        out = step(self, *args, **kwargs)
        # (its answer: a DecodeResult, no code; GENERAL: solve counts it)
        if out is not None and getattr(out, "code", None) != _numba_stream.GENERAL:
            counts["fast"] += 1
        return out

    def counted_l0_step(self, *args, **kwargs):  # l0's compiled step, likewise
        out = l0_step(self, *args, **kwargs)
        if out is not None and getattr(out, "code", None) != L0Step.GENERAL:
            counts["l0"] += 1
        return out

    SecureDecoder.solve, fast_module.CompiledStep.__call__ = counted_solve, counted_step
    L0Step.__call__ = counted_l0_step
    try:
        yield
    finally:
        SecureDecoder.solve, fast_module.CompiledStep.__call__ = solve, step
        L0Step.__call__ = l0_step


@contextmanager
def _own_decoders():
    """``run_mitm`` with every KF+SE row decoding for itself (the results handed in ignored)."""
    make, run = mitm.make_estimators, mitm.run_checked

    def make_own(*args, **kwargs):
        kwargs["own_decoders"] = True
        return make(*args, **kwargs)

    def run_own(filt, Ys, *args, decoded=None, **kwargs):
        return run(filt, Ys, *args, **kwargs)  # a filter with a decoder decodes each row

    mitm.make_estimators, mitm.run_checked = make_own, run_own
    try:
        yield
    finally:
        mitm.make_estimators, mitm.run_checked = make, run


def one_run(way: str, scenario) -> tuple[float, Counter, dict, int]:
    counts: Counter = Counter()
    with _counting(counts):
        if way == "own":
            with _own_decoders():
                t0 = time.process_time()
                r = mitm.run_mitm(scenario)
        else:
            t0 = time.process_time()
            r = mitm.run_mitm(scenario)
        seconds = time.process_time() - t0
    windows = r.info["steps"] - r.info["horizon"] + 1
    return seconds, counts, r.metrics, windows


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--duration", type=float, default=None,
                    help="seconds of flight (default the scenario's)")
    args = ap.parse_args(argv)
    s = load_scenario("mitm")
    if args.duration is not None:
        s = s.replace(duration=args.duration)
    ways = ("shared", "own")
    for way in ways:  # warm-up: compilation, numba's cache, the cached design
        one_run(way, s)
    times = {w: [] for w in ways}
    per_window, metrics = {}, {}
    for _ in range(args.repeats):
        for way in ways:
            sec, counts, met, windows = one_run(way, s)
            times[way].append(sec)
            # the flown loop and the LQR loop beside it both decode with fast
            per_window[way] = {m: c / windows for m, c in sorted(counts.items())}
            metrics[way] = met
    ratios = np.array(times["own"]) / np.array(times["shared"])
    out = {
        "windows": windows,
        # fast's count includes the LQR loop's one pass beside the flown loop (1 a window)
        "decodes_per_window": per_window,
        "cpu_s_median": {w: float(np.median(times[w])) for w in ways},
        "cpu_s_all": times,
        "own_over_shared_median_of_pairs": float(np.median(ratios)),
        # the rows both ways have: the same filters on the same windows
        "kfse_position_rmse": {w: {k: v["position_rmse"] for k, v in metrics[w].items()
                                   if k.startswith("KF+SE")} for w in ways},
    }
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
