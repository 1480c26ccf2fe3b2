"""``python -m bench`` (or ``make bench``): per-window decode time of each exact l1 method.

Builds the paper's hardest random setting (n = 10 states, p = 5 sensors, q = 2 attacked sensors per
step, the pair drawn anew each step, attacks ~100× the signal) for T = 16, 46, 100, and the
quadrotor with the secure gain when ``secest.models.quadrotor`` exists; decodes the same sliding
windows (one attacked trajectory per system) with every method, side by side in one run, and prints
one table: p50 / p95 / p99 / max µs per window (pooled over the systems), windows/s, the ratio of
each median to the paper's ``qr-lp`` and (when highspy is installed: ``make bench`` installs it) to
highspy on the LAD dual warm-started from the previous window's basis, the share of windows at the
l1 optimum (status optimal and objective equal, to 1e-7, to the smallest objective among the
answers certified optimal: ``lad``'s HiGHS or ``fast``'s certificate), and which path produced the
fast answers. Every decoder answers two windows (a stream: a window and two steps) before its
timing, so imports, numba's cache load and HiGHS's first call are not in the figures.
Batched rows: the sliding windows in order on one thread (``decode_many`` guesses each from its
predecessor), the same windows shuffled (no window follows its predecessor: the figure for
independent windows), in order on two threads (windows/s on 2 cores), and by two decoders at
once, each on its own Python thread (the compiled batch releases the GIL: what a server with one
decoder per vehicle gets from two cores; the time is the wall time / 2N, the CPU column each
thread's); their time is the batch total / N (a mean, so only the median over repeats is
shown). The CPU columns are thread CPU time (a batch: process CPU time, every thread) over the
same calls: on a loaded machine the wall-time tail holds the waits for a core, the CPU tail only
the decoder's own work.
``SecureKalmanFilter.step`` is timed on the streaming row's measurements: the difference of the
medians is what the filter adds to its decode. Then the memory of one stream and a profile of
where the streaming path's time goes. The table is also written as JSON (``--out``, default
``bench/results.json``) with the machine's load average and a calibration line (numpy's 10×10
solve and Φᵀw timed here).

BLAS runs single-threaded (``OPENBLAS_NUM_THREADS=1``, ``OMP_NUM_THREADS=1``, set by the
``bench`` package before numpy is imported, for this process only): the figures are per window
on one core.
Timing is never a test: ``make test`` checks exactness only.

    .venv/bin/python -m bench [--windows 1000] [--systems 5] [--out bench/results.json] [--quick]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np

import secest
from secest.decoders import fast as fastmod
from secest.io import write_json_atomic

N_QR = {16: 30, 46: 10, 100: 3}  # the paper's form is slow: fewer windows at long horizons
OPT_RTOL = 1e-7
#: the filter's row: its decode's optimality is the streaming row's (not re-checked: "–")
FILTER_ROW = "SecureKalmanFilter.step (KF+SE)"


def random_system(rng, n=10, p=5, lam_range=(0.5, 0.99)) -> secest.LTISystem:
    """n distinct positive real eigenvalues, dense random C: full supports (Theorem 1 applies)."""
    lam = np.sort(rng.uniform(*lam_range, n))
    V = rng.normal(size=(n, n))
    A = V @ np.diag(lam) @ np.linalg.solve(V, np.eye(n))
    return secest.LTISystem(A, rng.normal(size=(p, n)))


def attacked_stream(rng, system, steps, q, scale=1e2):
    """y(k) = C x(k) + e(k), x(k+1) = A x(k); q sensors attacked per step, drawn anew."""
    x = rng.normal(size=system.n_states)
    p = system.n_sensors
    Y = np.empty((steps, p))
    for k in range(steps):
        y = system.C @ x
        idx = rng.choice(p, size=q, replace=False)
        y[idx] += rng.normal(size=q) * scale * (1 + np.abs(y).max())
        Y[k] = y
        x = system.A @ x
    return Y


def quadrotor_case():
    """(name, system, T) for the quadrotor with the secure gain, or None if not available."""
    try:
        from secest.design import design_secure_gain
        from secest.models import quadrotor
    except ImportError:
        return None
    quad = quadrotor()
    sensors = ("p_x", "p_y", "p_z", "theta_x", "theta_y")
    design = design_secure_gain(quad.open_loop(*sensors), Q=quad.Q, R=quad.R, n_starts=1)
    T = design.horizon if design.horizon else 46
    T = int(min(max(T, 10), 100))
    system = secest.LTISystem(design.A_closed, quad.measure(*sensors))
    return f"quadrotor secure gain, {len(sensors)} sensors", system, T, design.margin


#: per-window CPU times of the last ``_timed`` call (thread CPU time: what the decoder costs
#: without the waits of a loaded machine, which are in the wall-time tail)
_CPU: list = []


def _timed(fn, items):
    out, times, cpu = [], [], []
    wall, thread = time.perf_counter_ns, time.thread_time_ns
    for it in items:
        c0, t0 = thread(), wall()
        out.append(fn(it))
        t1, c1 = wall(), thread()
        times.append(t1 - t0)
        cpu.append(c1 - c0)
    _CPU[:] = [np.array(cpu) / 1e3]
    return out, np.array(times) / 1e3


def _used(stream):
    """``stream.update`` as a caller uses it: the answer's ``x0`` read (a stepped answer's
    fields are made at their first read; timing the update alone would leave that cost out)."""
    def update(y):
        res = stream.update(y)
        if res is not None:
            res.x0  # noqa: B018 -- the read is what is timed
        return res
    return update


def _row(name, times_us, exact, paths=None, note="", per_window=True):
    """One table row. ``per_window``: ``times_us`` holds one time per window (percentiles);
    else one per-window mean per repeat of a batch (percentiles of a handful of repeats say
    nothing: only the median is reported, with the throughput)."""
    t = np.asarray(times_us, float)
    med = float(np.median(t))
    row = {
        "method": name,
        "windows": int(len(t)) if per_window else None,
        "median_us": med,
        "p95_us": float(np.percentile(t, 95)) if per_window else None,
        "p99_us": float(np.percentile(t, 99)) if per_window else None,
        "max_us": float(t.max()) if per_window else None,
        "windows_per_s": 1e6 / med,
        "certified_optimal": float(exact) if exact == exact else None,  # None: not checked
        "paths": paths or {},
        "note": note,
    }
    return row


def _at_optimum(status, objective, ref) -> bool:
    """Status optimal (None: not reported, as for highspy's objective row) and the objective
    equal to the reference optimum to ``OPT_RTOL``."""
    return (status is None or status == secest.DecodeStatus.OPTIMAL) and bool(
        abs(objective - ref) <= OPT_RTOL * max(ref, 1e-300))


def _paths(paths):
    out: dict[str, int] = {}
    for p in paths:
        out[p] = out.get(p, 0) + 1
    return out


def highspy_warm(system, T, W):
    """highspy on the LAD dual ``max Yᵀw, Φᵀw = 0, |w| ≤ 1`` (Φ is the same for every window of
    a time-invariant system: only the cost changes), warm-started from the previous window's
    basis: ``changeColsCost`` + ``run``. Returns (objectives, µs per window) of ``W[1:]`` (``W[0]``
    is the cold start, not timed), or None when highspy is not installed."""
    try:
        import highspy
    except ImportError:
        return None
    Phi = system.observability(T)
    m, n = Phi.shape
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = m, n
    lp.col_cost_ = np.zeros(m)
    lp.col_lower_, lp.col_upper_ = -np.ones(m), np.ones(m)
    lp.row_lower_ = lp.row_upper_ = np.zeros(n)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = np.arange(0, m * n + 1, n, dtype=np.int32)
    lp.a_matrix_.index_ = np.tile(np.arange(n, dtype=np.int32), m)
    lp.a_matrix_.value_ = np.ascontiguousarray(Phi).ravel()
    h.passModel(lp)
    idx = np.arange(m, dtype=np.int32)

    def solve(Y):
        h.changeColsCost(m, idx, -np.ascontiguousarray(Y).ravel())
        h.run()
        return -h.getInfo().objective_function_value

    solve(W[0])  # the cold start, outside the timing
    return _timed(solve, W[1:])


def sliding_windows(Ys, T):
    """The stream's windows of ``T`` steps as one contiguous array: ``W[i] = Ys[i:i+T]``."""
    p = Ys.shape[1]
    return np.ascontiguousarray(np.lib.stride_tricks.sliding_window_view(Ys, (T, p))[:, 0])


def bench_case(name, systems, T, q, windows, rng, quick):
    """Every method on the same windows: ``windows`` sliding windows split over ``systems`` (one
    attacked trajectory each), times pooled over the systems (one system alone is a lucky or an
    unlucky draw: the share of windows where l1 fails varies from system to system)."""
    systems = list(systems)
    per = max(2, windows // len(systems))
    data = []
    for system in systems:
        Ys = attacked_stream(rng, system, per + T - 1, q)
        W = sliding_windows(Ys, T)
        data.append((system, Ys, W))  # W[i] = Ys[i:i+T], (per, T, p)
    acc: dict[str, dict] = {}

    def add(label, times, ok, paths=(), note="", per_window=True, cpu=None):
        e = acc.setdefault(label, {"t": [], "ok": [], "paths": [], "note": note,
                                   "per_window": per_window, "cpu": []})
        e["t"].append(np.asarray(times, float))
        if cpu is None and per_window and _CPU and len(_CPU[0]) == len(times):
            cpu = _CPU[0]
        if cpu is not None:
            e["cpu"].append(np.asarray(cpu, float))
        e["ok"].append(np.asarray(ok, float))  # NaN: not checked (the filter's row)
        e["paths"].extend(paths)

    def exact(results, ref_obj):
        return [_at_optimum(r.status, r.objective, o)
                for r, o in zip(results, ref_obj, strict=False)]

    n_qr = max(1, N_QR.get(T, 5) // (3 if quick else 1) // len(systems) + 1)
    per_mean = "per window = batch time / N (a mean); p95 over repeats"
    for system, Ys, W in data:
        # warm-up: every decoder answers two windows before its timing (imports, numba's cache
        # load or compilation, HiGHS's first call stay out of the figures)
        lad = secest.SecureDecoder(system, T, method="lad")
        _warm(lad.decode, W)
        lad_res, t_lad = _timed(lad.decode, W)
        fast = secest.SecureDecoder(system, T, method="fast")
        _warm(fast.decode, W)
        f_res, t_f = _timed(fast.decode, W)
        # the reference optimum: the smallest objective of an answer certified optimal (lad's
        # HiGHS, or fast's own certificate); a solver that fails on a window misses it
        ref = [min((r.objective for r in pair if r.status == secest.DecodeStatus.OPTIMAL),
                   default=np.nan) for pair in zip(lad_res, f_res, strict=True)]
        qr = secest.SecureDecoder(system, T, method="qr-lp")
        _warm(qr.decode, W)
        qr_res, t_qr = _timed(qr.decode, W[:n_qr])
        add("qr-lp (paper, scipy HiGHS)", t_qr, exact(qr_res, ref))
        add("lad (LAD dual, scipy HiGHS)", t_lad, exact(lad_res, ref))
        hs = highspy_warm(system, T, W)
        if hs is not None:
            objs, t_hs = hs  # windows 1.. (window 0 is the cold start)
            add("highspy LAD dual, warm-started (objective)", t_hs,
                [_at_optimum(None, o, r) for o, r in zip(objs, ref[1:], strict=True)],
                note="changeColsCost + run from the previous basis; objective only")
        add(f"fast, decode per window ({fast.full.engine})", t_f, exact(f_res, ref),
            [r.path for r in f_res])
        if fast.full.engine == "numba":
            fnp = secest.SecureDecoder(system, T, method="fast", engine="numpy")
            _warm(fnp.decode, W)
            k = min(len(W), max(2, (30 if quick else 60) // len(systems)))
            n_res, t_n = _timed(fnp.decode, W[:k])
            add("fast, decode per window (numpy)", t_n, exact(n_res, ref[:k]),
                [r.path for r in n_res])
        stream = secest.StreamingDecoder(system, T)
        for y in Ys[: T + 2]:  # warm-up, then the same stream from its start, timed
            stream.update(y)
        stream.reset()
        for y in Ys[: T - 1]:
            stream.update(y)
        s_res, t_s = _timed(_used(stream), Ys[T - 1 :])
        add("streaming update", t_s, exact(s_res, ref), [r.path for r in s_res])
        t_kf = filter_steps(system, T, Ys)
        if t_kf is not None:
            add(FILTER_ROW, t_kf, [np.nan] * len(t_kf),
                note="Algorithm 1 per measurement: its streaming decode + the filter's work")

        def batched(rows, order, W=W, ref=ref):
            """Each ``(label, decoder, note)`` of ``rows`` decodes ``W[order]`` 7 times, the
            rows taking turns within each repeat (their order alternating), so that rows set
            side by side meet the same moments of the host."""
            total = {label: [] for label, _, _ in rows}
            cpu = {label: [] for label, _, _ in rows}
            batch = {}
            for rep in range(2 if quick else 7):  # (a batch takes ~40 ms: its median over 7)
                for label, dec, _ in (rows if rep % 2 == 0 else rows[::-1]):
                    c0, t0 = time.process_time_ns(), time.perf_counter_ns()
                    batch[label] = dec.decode_many(W[order])
                    total[label].append((time.perf_counter_ns() - t0) / 1e3)
                    cpu[label].append((time.process_time_ns() - c0) / 1e3)
                    if isinstance(dec, _Pair):  # 2N windows in the time; CPU: the threads' mean
                        total[label][-1] /= 2
                        cpu[label][-1] = sum(dec.cpu_ns) / 2e3
            for label, dec, note in rows:
                b = batch[label]
                answers = [b, dec.second] if isinstance(dec, _Pair) else [b]
                ok = [_at_optimum(st, o, r) for a in answers for st, o, r in
                      zip(a.status, a.objective, np.asarray(ref)[order], strict=True)]
                # one "time" per repeat: the batch's total, divided by the pooled N below
                add(label, total[label], ok, list(b.path), note, per_window=False,
                    cpu=cpu[label])

        fast.decode_many(W[:3])  # compile / load the batch kernel outside the timing
        every = np.arange(len(W))
        batched([(f"batched decode_many (N={per * len(systems)}), 1 thread", fast,
                  per_mean + "; consecutive windows: the shift guess applies")], every)
        shuffled = np.random.default_rng(0).permutation(len(W))
        batched([("batched, windows shuffled, 1 thread", fast,
                  per_mean + "; no window follows its predecessor: cold IRLS starts")], shuffled)
        if fast.full.engine == "numba":
            fast2 = secest.SecureDecoder(system, T, method="fast", threads=2)
            static = static_halves(system, T)
            other = secest.SecureDecoder(system, T, method="fast")
            for dec in (fast2, static, other):
                dec.decode_many(W[:4])
            batched([
                ("batched decode_many, 2 threads", fast2, per_mean + "; two cores, throughput"),
                ("batched, 2 threads, static halves", static,
                 per_mean + "; the same kernel with steals off: each thread its half, the split "
                 "before the balanced schedule (the reference for it; repeats alternate with "
                 "the row above)"),
            ], every)
            batched([("batched, two decoders on two Python threads", _Pair(fast, other),
                      per_mean + " (each thread decodes all N); each thread's CPU time / N: "
                      "what the host gives a core while both run")], every)
    rows = []
    N = per * len(systems)
    for label, e in acc.items():
        if label.startswith("batched"):
            reps = np.sum(e["t"], axis=0) / N  # per repeat: sum over systems of batch totals / N
            cpu = np.sum(e["cpu"], axis=0) / N if e["cpu"] else None
        else:
            reps = np.concatenate(e["t"])
            cpu = np.concatenate(e["cpu"]) if e["cpu"] else None
        row = _row(label, reps, np.mean(np.concatenate(e["ok"])), _paths(e["paths"]),
                   note=e["note"], per_window=e["per_window"])
        row["cpu_median_us"] = None if cpu is None else float(np.median(cpu))
        row["cpu_p99_us"] = (None if cpu is None or not e["per_window"]
                             else float(np.percentile(cpu, 99)))
        rows.append(row)
    base = rows[0]["median_us"]
    warm = next((r["median_us"] for r in rows if r["method"].startswith("highspy")), None)
    for r in rows:
        r["ratio_to_qr_lp"] = base / r["median_us"]
        r["ratio_to_highspy_warm"] = warm / r["median_us"] if warm else None
    med = {r["method"]: r["median_us"] for r in rows}
    overhead = None
    if FILTER_ROW in med:
        overhead = med[FILTER_ROW] - med["streaming update"]
    return {"case": name, "T": T, "q": q, "n": systems[0].n_states, "p": systems[0].n_sensors,
            "windows": N, "systems": len(systems), "rows": rows,
            "filter_overhead_us": overhead}, data


class _Pair:
    """Two decoders, each on its own Python thread, decoding the same windows at once (the
    compiled batch releases the GIL): ``decode_many`` returns the first's answer, ``second``
    holds the second's and ``cpu_ns`` each thread's CPU time of the last call (the wall time
    covers both: 2N windows)."""

    def __init__(self, a, b):
        self.decoders = (a, b)
        self.second = None
        self.cpu_ns = (0, 0)

    def decode_many(self, W):
        out, cpu = [None, None], [0, 0]

        def run(i):
            c0 = time.thread_time_ns()
            out[i] = self.decoders[i].decode_many(W)
            cpu[i] = time.thread_time_ns() - c0

        t = threading.Thread(target=run, args=(1,))
        t.start()
        run(0)
        t.join()
        self.second, self.cpu_ns = out[1], tuple(cpu)
        return out[0]


def static_halves(system, T, threads=2):
    """A ``threads`` decoder whose batch kernel never steals (a run would have to be longer
    than any batch): each thread decodes its contiguous share, the split before the balanced
    schedule — the reference the 2-thread rows are set beside."""
    dec = secest.SecureDecoder(system, T, method="fast", threads=threads)
    dec.method_for(None)._min_steal = 2**62
    return dec


def _warm(fn, W):
    for Y in W[:2]:
        fn(Y)


def filter_steps(system, T, Ys):
    """µs per ``SecureKalmanFilter.step`` (method fast) over the stream ``Ys`` after a warm-up;
    its decode is the streaming row's (the same measurements, the same decoder class)."""
    n, p = system.n_states, system.n_sensors
    try:
        kf = secest.SecureKalmanFilter(system, 1e-6 * np.eye(n), 1e-6 * np.eye(p), T)
    except (TypeError, AttributeError):  # the filter's signature moved: say so, do not guess
        return None
    for y in Ys[: T + 2]:
        kf.step(y)
    kf.reset()
    for y in Ys[: T - 1]:
        kf.step(y)
    return _timed(kf.step, Ys[T - 1 :])[1]


def memory_per_stream(system, T, Ys):
    """Bytes allocated by one StreamingDecoder (own prepared decoder) after a window of updates."""
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    s = secest.StreamingDecoder(system, T)
    for y in Ys[: T + 2]:
        s.update(y)
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    total = sum(st.size_diff for st in after.compare_to(before, "filename"))
    window = s._Y.nbytes + s._U.nbytes
    prepared = s.decoder.phi.nbytes + getattr(s.decoder.full, "prepared_bytes", 0)
    return {"allocated_bytes": int(total), "window_buffer_bytes": int(window),
            "prepared_matrices_bytes": int(prepared)}


def profile_streaming(T, streams):
    """Where a streaming update's time goes: kernel (by path), certificate, pivots, pooled
    over ``streams`` (``(system, Ys, ...)`` tuples, one stream each).

    The compiled step runs the kernel inside one call, so the kernel is timed on a second pass
    over the same stream through the front end (``StreamingDecoder`` without its compiled step:
    the same guesses, tested equal), one Python-level ``window_kernel`` call per window; the
    update time is the compiled step's. The kernel's times include numba's dispatch of its
    arguments (its dispatcher, called from Python), which the compiled step skips (it calls
    the compiled entry point): they are not to be subtracted from the update's (the update's
    own Python is ``bench.ab_step``'s figure). The certificate is computed inside the kernel;
    its cost is timed separately afterwards on the same windows (one compiled call each, so it
    includes numba's dispatch, ~0.3 µs).
    """
    k = fastmod._load_numba()
    if k is None:
        return {"note": "numba not installed: numpy engine; profile with cProfile instead"}
    records = []
    orig = k.window_kernel
    saved = []
    updates = []
    cert_t = []

    def timed_kernel(*a):
        t0 = time.perf_counter_ns()
        out = orig(*a)
        records.append((time.perf_counter_ns() - t0, out[0], out[1]))
        saved.append((a[3].copy(), a[12], a[13]))  # r, x, w
        return out

    for system, Ys, *_ in streams:
        s = secest.StreamingDecoder(system, T)
        for y in Ys[: T - 1]:  # the window fills: no kernel call yet
            s.update(y)
        _, t_upd = _timed(_used(s), Ys[T - 1 :])
        updates.append(t_upd)
        front = secest.StreamingDecoder(system, T)
        front._step = None  # the same stream through the front end, kernel timed per call
        k.window_kernel = timed_kernel
        try:
            for y in Ys:
                front.update(y)
        finally:
            k.window_kernel = orig
        meth = s.decoder.full
        figs = np.empty(4)
        dual = np.empty(system.n_states)
        for i, (r, x, w) in enumerate(saved[:1] + saved):  # the first call warms the entry point
            attack = np.empty_like(r)
            t0 = time.perf_counter_ns()
            k._figures_ok(meth._PhiT, r, x, w, meth._col_scale, attack, figs, 1e-7, dual)
            if i:
                cert_t.append(time.perf_counter_ns() - t0)
        saved.clear()  # this stream's windows, certified and timed
    t_upd = np.concatenate(updates)
    rec = np.array(records, dtype=float)
    kt = rec[:, 0] / 1e3
    pred = rec[:, 1] == k.PREDICTED
    simp = rec[:, 1] == k.SIMPLEX
    piv = rec[simp, 2]
    out = {
        "update_median_us": float(np.median(t_upd)),
        "update_mean_us": float(t_upd.mean()),
        "kernel_median_us": float(np.median(kt)),
        "kernel_mean_us": float(kt.mean()),
        "certificate_in_kernel_mean_us": float(np.mean(cert_t) / 1e3),
        "share_predicted": float(pred.mean()),
        "kernel_predicted_median_us": float(np.median(kt[pred])) if pred.any() else None,
        "share_simplex": float(simp.mean()),
        "kernel_simplex_median_us": float(np.median(kt[simp])) if simp.any() else None,
        "simplex_mean_pivots": float(piv.mean()) if piv.size else None,
    }
    if piv.size > 2:
        # per pivot: slope of kernel time against pivots on the simplex windows
        slope, icpt = np.polyfit(piv, kt[simp], 1)
        out["per_pivot_us"] = float(slope)
        out["simplex_fixed_us"] = float(icpt)
    return out


def calibration():
    """The floor operations of the issue, timed on this machine: numpy 10×10 solve and Φᵀw at
    T = 46 (the issue measured ~5 µs and ~1 µs), so the table can be compared across machines."""
    import timeit

    rng = np.random.default_rng(0)
    a, b = rng.random((10, 10)), rng.random(10)
    P, w = rng.random((230, 10)), rng.random(230)
    best = lambda f: min(timeit.repeat(f, number=2000, repeat=5)) / 2000 * 1e6  # noqa: E731
    return {"numpy_solve_10x10_us": best(lambda: np.linalg.solve(a, b)),
            "numpy_PhiT_w_us": best(lambda: P.T @ w)}


def _ratio(x):
    return "–" if x is None else f"{x:.2f}" if x < 1 else f"{x:.1f}" if x < 10 else f"{x:.0f}"


def _us(x):
    return "–" if x is None else f"{x:.1f}" if x < 1000 else f"{x:.0f}"


def _pct(x):
    return "–" if x is None else f"{100 * x:.1f}%"


def _fmt_table(cases):
    lines = []
    head = (f"{'method':40s} {'p50 µs':>8s} {'p95':>8s} {'p99':>8s} {'max':>8s} "
            f"{'CPU p50':>8s} {'CPU p99':>8s} "
            f"{'× qr-lp':>8s} {'× highspy':>9s} {'windows/s':>10s} {'optimal':>8s}  paths")
    for c in cases:
        lines.append(f"\n== {c['case']}: n={c['n']} p={c['p']} T={c['T']} q={c['q']}, "
                     f"{c['windows']} sliding windows of {c['systems']} attacked "
                     f"trajector{'y' if c['systems'] == 1 else 'ies'} (one per system)")
        lines.append(head)
        for r in c["rows"]:
            paths = ", ".join(f"{k} {v}" for k, v in sorted(r["paths"].items()))
            lines.append(
                f"{r['method']:40s} {_us(r['median_us']):>8s} {_us(r['p95_us']):>8s} "
                f"{_us(r['p99_us']):>8s} {_us(r['max_us']):>8s} "
                f"{_us(r['cpu_median_us']):>8s} {_us(r['cpu_p99_us']):>8s} "
                f"{r['ratio_to_qr_lp']:8.0f} {_ratio(r['ratio_to_highspy_warm']):>9s} "
                f"{r['windows_per_s']:10.0f} {_pct(r['certified_optimal']):>8s}  {paths}"
            )
        if c.get("filter_overhead_us") is not None:
            lines.append(f"SecureKalmanFilter.step − streaming update (medians): "
                         f"{c['filter_overhead_us']:.1f} µs (target ≤ 15 µs)")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__.split("\n")[0])
    ap.add_argument("--windows", type=int, default=1000,
                    help="sliding windows per case (split over --systems)")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results.json")))
    ap.add_argument("--quick", action="store_true", help="fewer windows (a smoke run)")
    ap.add_argument("--seed", type=int, default=2016)
    ap.add_argument("--systems", type=int, default=5,
                    help="random systems per horizon, the windows split over them")
    args = ap.parse_args(argv)
    N = 60 if args.quick else args.windows
    load = os.getloadavg()
    print(f"secest bench — {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; BLAS threads "
          f"{os.environ.get('OPENBLAS_NUM_THREADS')}; fast engine "
          f"{'numba' if fastmod._load_numba() else 'numpy'}")
    calib = calibration()
    print(f"machine calibration: numpy 10×10 solve {calib['numpy_solve_10x10_us']:.1f} µs, "
          f"Φᵀw (230×10) {calib['numpy_PhiT_w_us']:.1f} µs (the issue measured ~5 and ~1 µs)")
    rng = np.random.default_rng(args.seed)
    cases, extra = [], {"calibration": calib}
    t_start = time.perf_counter()
    for T in (16, 46, 100):
        systems = [random_system(rng) for _ in range(args.systems)]
        case, data = bench_case("random systems", systems, T, 2, N, rng, args.quick)
        cases.append(case)
        if T == 46:
            system, Ys, _ = data[0]
            extra["memory_per_stream"] = memory_per_stream(system, T, Ys)
            extra["streaming_profile"] = profile_streaming(T, data)
    quad = None
    try:
        quad = quadrotor_case()
    except Exception as err:  # the design may not converge on every version; say so
        extra["quadrotor"] = f"skipped: {type(err).__name__}: {err}"
    if quad is None and "quadrotor" not in extra:
        extra["quadrotor"] = "skipped: secest.models.quadrotor not available"
    if quad is not None:
        name, system, T, margin = quad
        q = secest.analyze(system).max_correctable or 1
        case, _ = bench_case(name, [system], T, q, N, rng, args.quick)
        case["support_margin"] = margin
        cases.append(case)
    from .bench_l0 import format_row, measure

    extra["l0_streaming"] = measure(rng, N, args.systems)
    try:
        __import__("highspy")
        extra["highspy"] = "benchmarked: warm-started LAD dual row"
    except ImportError:
        extra["highspy"] = "not installed: skipped (pip install highspy, or make bench)"
    try:
        __import__("cvxpy")
        extra["cvxpy"] = "installed but not benchmarked (a modelling layer over the same solvers)"
    except ImportError:
        extra["cvxpy"] = "not installed: skipped"
    print(_fmt_table(cases))
    print("\nmemory per stream (T=46):", extra["memory_per_stream"])
    print("streaming profile (T=46):", {k: (round(v, 2) if isinstance(v, float) else v)
                                        for k, v in extra["streaming_profile"].items()})
    print("\nl0 (streaming, ms per update; the quadrotor with 1 cm noise and tol = 4 cm):")
    for row in extra["l0_streaming"]:
        print(format_row(row))
    print("optional:", {k: extra[k] for k in ("highspy", "cvxpy", "quadrotor") if k in extra})
    elapsed = time.perf_counter() - t_start
    doc = {
        "machine": {"processor": platform.processor() or platform.machine(),
                    "cores": os.cpu_count(), "load_average": load,
                    "python": sys.version.split()[0], "numpy": np.__version__,
                    "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
                    "fast_engine": "numba" if fastmod._load_numba() else "numpy"},
        "cases": cases,
        **extra,
        "elapsed_s": elapsed,
    }
    path = write_json_atomic(args.out, doc)
    print(f"\nwrote {path} in {elapsed:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
