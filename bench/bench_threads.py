"""``python -m bench.bench_threads``: what two cores give a batch, and what the host gives a core.

On ``make bench``'s T = 46 random systems (n = 10, p = 5, q = 2; 200 consecutive windows each),
in rounds whose order alternates, one ``decode_many`` per system and round:

- ``1 thread``: ``method="fast"``, one core;
- ``threads=2``: the same batch on numba's thread pool, each thread starting on its half and
  the one done first taking the back half of what the other has left (the decoder's schedule);
- ``threads=2, static halves``: the same kernel with the steals turned off — each thread its
  half, the split the decoder used before: the reference for the schedule, side by side;
- ``two decoders, two threads``: two single-threaded decoders, each on its own Python thread,
  decode the same batch at once (the compiled batch releases the GIL); windows/s counts both;
- the same ``after a threads=2 batch``: right after a ``threads=2`` call, as a program that
  mixes the two meets it (OpenMP's wait policy decides whether the pool's thread then sleeps
  or spins on a core: the line above the table says which is in effect);
- ``two processes``: two single-threaded processes decoding at once (no shared memory, no
  GIL, no thread pool: what the host gives two busy cores), each its own median.

Per row: windows/s from the median round, and each thread's CPU µs per window (thread CPU
time: a thread slowed by the host or by a spinning neighbour shows it there, while the
1-thread row's is the decoder alone). Every window of every row is checked at the l1 optimum
that HiGHS finds (``method="lad"``, solved once before the timing: the same objective to 1e-7).

    .venv/bin/python -m bench.bench_threads [--rounds 9]
    OMP_WAIT_POLICY=ACTIVE GOMP_SPINCOUNT=300000 .venv/bin/python -m bench.bench_threads

(the second: libgomp's behaviour when ``OMP_WAIT_POLICY`` is unset, which ``secest`` replaces
by ``PASSIVE``; ``ACTIVE`` alone spins without end.)
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import secest  # noqa: E402

from .__main__ import _Pair, sliding_windows, static_halves  # noqa: E402
from .bench_streaming import T_RANDOM, bench_streams  # noqa: E402


def _cases(pool: bool = True):
    """(windows, decoder, a second decoder, a threads=2 decoder, one with static halves) per
    system (no thread pool started when not ``pool``: the two-processes row's workers)."""
    out = []
    for system, Ys in bench_streams():
        W = sliding_windows(Ys, T_RANDOM)
        one = secest.SecureDecoder(system, T_RANDOM, method="fast")
        other = secest.SecureDecoder(system, T_RANDOM, method="fast")
        two = secest.SecureDecoder(system, T_RANDOM, method="fast", threads=2 if pool else 1)
        static = static_halves(system, T_RANDOM, threads=2 if pool else 1)
        for d in (one, other, two, static):
            d.decode_many(W[:4])  # compiled (or loaded) outside the timing
        out.append((W, one, other, two, static))
    return out


def _round(cases, row):
    """One round of ``row`` over every system: (wall ns, windows, [thread cpu ns], answers)."""
    wall, windows, cpu, answers = 0, 0, [], []
    for W, one, other, two, static in cases:
        if row == "after":
            two.decode_many(W[:20])  # a short threads=2 batch just before (not timed)
        t0 = time.perf_counter_ns()
        clock = time.process_time_ns if row in ("two", "static") else time.thread_time_ns
        c0 = clock()
        if row in ("pair", "after"):
            pair = _Pair(one, other)
            got = [pair.decode_many(W), pair.second]
            cpu.extend(pair.cpu_ns)
            windows += 2 * len(W)
        else:
            got = [{"one": one, "two": two, "static": static}[row].decode_many(W)]
            cpu.append(clock() - c0)  # threads=2: every thread's (the process's)
            windows += len(W)
        wall += time.perf_counter_ns() - t0
        answers.append(got)
    return wall, windows, cpu, answers


ROWS = (("one", "1 thread"), ("two", "threads=2 (numba's pool)"),
        ("static", "threads=2, static halves"),
        ("pair", "two decoders, two threads"), ("after", "the same, after a threads=2 batch"))


def _child(rounds: int) -> None:
    """A worker of the two-processes row: prints its median µs per window."""
    cases = _cases(pool=False)
    per = []
    for _ in range(rounds):
        wall, n, _, _ = _round(cases, "one")
        per.append(wall / n / 1e3)
    print(float(np.median(per)))


def two_processes(rounds: int) -> list[float]:
    """Two single-threaded workers at once; each one's median µs per window."""
    cmd = [sys.executable, "-m", "bench.bench_threads", "--child", "--rounds", str(rounds)]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate()[0].strip().splitlines() for p in procs]
    for p, out in zip(procs, outs, strict=True):
        if p.returncode != 0 or not out:
            raise SystemExit(f"bench.bench_threads: a two-processes worker failed (exit code "
                             f"{p.returncode}); run it alone: {' '.join(cmd)}")
    return [float(out[-1]) for out in outs]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_threads",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(args.rounds)
        return 0
    cases = _cases()
    import numba

    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; {os.cpu_count()} cores; "
          f"numba {numba.__version__}, threading layer {numba.threading_layer()}; "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}")
    ref = []  # each window's l1 optimum by HiGHS (the LAD dual), independent of the fast path
    for W, one, *_ in cases:
        lad = secest.SecureDecoder(one.system, T_RANDOM, method="lad")
        ref.append(np.array([lad.decode(w).objective for w in W]))
    stats = {key: {"rate": [], "cpu": []} for key, _ in ROWS}
    ok = {key: [] for key, _ in ROWS}
    for rnd in range(args.rounds):
        order = ROWS if rnd % 2 == 0 else ROWS[::-1]
        for key, _ in order:
            wall, n, cpu, answers = _round(cases, key)
            stats[key]["rate"].append(n / wall * 1e9)
            stats[key]["cpu"].append(np.sum(cpu) / n / 1e3)
            for r0, got in zip(ref, answers, strict=True):
                for res in got:
                    ok[key].extend(np.isclose(res.objective, r0, rtol=1e-7, atol=0.0))
    print(f"{'':36} {'windows/s':>10} {'CPU µs/window':>14} {'at the optimum':>15}")
    for key, label in ROWS:
        rate = float(np.median(stats[key]["rate"]))
        cpu = float(np.median(stats[key]["cpu"]))
        print(f"{label:36} {rate:10.0f} {cpu:14.1f} {100 * np.mean(ok[key]):14.1f}%")
    per = two_processes(args.rounds)
    total = sum(1e6 / p for p in per)
    print(f"{'two processes at once':36} {total:10.0f} {'/'.join(f'{p:.1f}' for p in per):>14}"
          f" {'':>15}")
    print("(CPU µs/window: CPU time per window decoded, of the threads that decoded it — "
          "threads=2: the process's, so a pool thread left spinning counts; two processes: each "
          "one's wall µs per window)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
