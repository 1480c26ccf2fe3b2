"""``python -m bench.profile_simplex``: where the compiled kernel's time goes on the windows it
solves by dual simplex (the l1 "spontaneous errors"), n = 10, p = 5, q = 2, T = 46.

Captures the kernel calls of three streams, then times on each simplex window (best of 20, warm
caches): the whole kernel, the dual simplex alone from the same start basis, and the start-basis
selection. What is left (residuals, refits, the failed witness search, the certificate) is the
difference. The ``cold_`` figures are the same split with each window timed once per round,
the windows in sequence (best of 3 rounds), as a stream meets them: a window repeated 20 times
trains the branch predictor on its data. Then, on the simplex windows that follow one: how
many rows of the previous optimal basis stay in the window and how many of those are in the
new optimum, whether the start basis picked by score alone already holds them, and the pivots
from the start picked with and without them as candidates. With ``--starts``
(``main(starts=True)``), the pivots on every simplex window from each start the kernel could
take: the basis picked by the residuals of the propagated generic vertex (the kernel's start
where there is one), of the exact-fit track's prediction, and of IRLS (the cold start); and
the witness search's trade-offs (the Newton step at which it finds a witness or a Farkas proof,
how windows after a simplex window end, the Farkas start against ``x_alt``'s). With
``--against <other checkout>/src``: an in-process A/B of the two checkouts' kernels on the
streams of ``bench.bench_streaming`` (:func:`against`): the window kernel by path, then the
one-thread batch kernel (its pivots and time). Needs numba.
"""

from __future__ import annotations

import time

import numpy as np

import secest
from secest.decoders import fast as fastmod
from secest.decoders._lad_numpy import fit_score, inverse_row_norms

from .__main__ import attacked_stream, random_system


def _best(f, *a, reps=20):
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter_ns()
        f(*a)
        best = min(best, time.perf_counter_ns() - t0)
    return best / 1e3


def main(T: int = 46, systems: int = 3, steps: int = 200, seed: int = 7,
         starts: bool = False) -> dict:
    k = fastmod._load_numba()
    if k is None:
        raise SystemExit("numba is not installed: pip install 'secest[fast]'")
    rng = np.random.default_rng(seed)
    calls = []
    orig = k.window_kernel

    def capture(*a):
        out = orig(*a)
        calls.append(([x.copy() if isinstance(x, np.ndarray) else x for x in a], out,
                      a[15].copy()))  # the final basis (filled on the simplex path)
        return out

    k.window_kernel = capture
    try:
        for _ in range(systems):
            system = random_system(rng)
            stream = secest.StreamingDecoder(system, T)
            stream._step = None  # through the front end: one Python-level kernel call a window
            for y in attacked_stream(rng, system, steps + T - 1, 2):
                stream.update(y)
            calls.append(None)  # a new stream
    finally:
        k.window_kernel = orig
    simplex = [c for c in calls if c is not None and c[1][0] == k.SIMPLEX]
    t_kernel, t_simplex, t_pick, pivots = [], [], [], []
    for args, _, _ in simplex:
        Phi, PhiT, pert, r, x_guess, _, x_alt, use_alt, pref, iopt, fopt = args[:11]
        m, n = Phi.shape
        t_kernel.append(_best(orig, *args))
        score = np.empty(m)
        k._res_t(PhiT, r, x_alt if use_alt else x_guess, score)
        score = fit_score(score, inverse_row_norms(Phi))  # the kernel's score
        basis = np.empty(n, np.int64)
        t_pick.append(_best(k._pick_basis, Phi, score, pref, basis))
        k._pick_basis(Phi, score, pref, basis)
        w = np.empty(m)

        def simplex_from_start(basis=basis, Phi=Phi, PhiT=PhiT, r=r, pert=pert, iopt=iopt,
                               fopt=fopt, w=w):
            return k._dual_simplex2(Phi, PhiT, r, pert, basis.copy(), iopt[0], fopt[1], w)

        t_simplex.append(_best(simplex_from_start))
        pivots.append(simplex_from_start()[1])
    out = {
        "windows": sum(c is not None for c in calls), "simplex_windows": len(simplex),
        "kernel_median_us": float(np.median(t_kernel)),
        "dual_simplex_median_us": float(np.median(t_simplex)),
        "pivots_median": float(np.median(pivots)),
        "per_pivot_us": float(np.median(np.asarray(t_simplex) / np.maximum(pivots, 1))),
        "start_basis_median_us": float(np.median(t_pick)),
    }
    out["rest_median_us"] = out["kernel_median_us"] - out["dual_simplex_median_us"] - out[
        "start_basis_median_us"]
    out.update(_cold(k, orig, calls, simplex))
    out.update(_warm_basis(k, calls, p=5))
    if starts:
        out.update(_start_pivots(k, simplex))
        out.update(_witness_exits(k, calls))
    return out


def _witness_exits(k, calls):
    """What a witness search that gave up sooner would trade: on the windows whose guess is an
    exact fit, the Newton step at which the search ends (``_lad_numpy.witness`` capped at 0, 1,
    … steps: the first cap that gives its verdict) — a witness found (the window is certified
    by prediction; fewer steps would send it to the simplex) or a Farkas proof (the simplex
    follows; fewer steps save nothing else) — and how the windows after a simplex window end
    (the predictor "the previous window needed the simplex"). Then, on the simplex windows
    with both a Farkas proof and ``x_alt``, the mean pivots from the start picked by the proof's
    ``λ`` (``farkas_score``) and by ``x_alt`` (the kernel's start there)."""
    from secest.decoders import _lad_numpy as L

    found, farkas, none, after = [], [], 0, {"simplex": 0, "predicted": 0}
    piv_farkas, piv_alt = [], []
    prev = None
    for c in calls:
        if c is None:
            prev = None
            continue
        args, out, _ = c
        Phi, PhiT, pert, r, x_guess, use_guess, x_alt, use_alt, pref, iopt, fopt, cs = args[:12]
        m, n = Phi.shape
        code = out[0]
        if prev == k.SIMPLEX and code in (k.SIMPLEX, k.PREDICTED):
            after["simplex" if code == k.SIMPLEX else "predicted"] += 1
        prev = code
        ztol = L.ZERO_RTOL * max(float(np.abs(r).max()), 1e-300)
        res = r - Phi @ x_guess
        if not use_guess or int((np.abs(res) <= ztol).sum()) <= n:
            continue
        for cap in range(iopt[2] + 1):
            _, _, w, _, proof = L.witness(Phi, r, x_guess.copy(), res.copy(), ztol, cap, cs)
            if w is not None or proof is not None:
                break
        if w is not None:
            found.append(cap)
        elif proof is not None:
            farkas.append(cap)
            if use_alt and code == k.SIMPLEX:
                rinv = inverse_row_norms(Phi)
                for score, into in ((L.farkas_score(Phi, proof, rinv), piv_farkas),
                                    (fit_score(r - Phi @ x_alt, rinv), piv_alt)):
                    b = np.empty(n, np.int64)
                    if k._pick_basis(Phi, score, pref, b):
                        ok, p = k._dual_simplex2(Phi, PhiT, r, pert, b, iopt[0], fopt[1],
                                                 np.empty(m))
                        into.append(p if ok else np.nan)
        else:
            none += 1
    out = {"exact_fit_windows": len(found) + len(farkas) + none,
           "witness_found": len(found), "witness_farkas": len(farkas), "witness_neither": none,
           "after_simplex_simplex": after["simplex"],
           "after_simplex_predicted": after["predicted"]}
    for cap in (0, 1, 2, 4, 8):
        out[f"found_after_step_{cap}_or_more"] = int(sum(f >= cap for f in found))
        out[f"farkas_after_step_{cap}_or_more"] = int(sum(f >= cap for f in farkas))
    if piv_alt:
        out["alt_farkas_windows"] = len(piv_alt)
        out["pivots_mean_farkas_start"] = float(np.nanmean(piv_farkas))
        out["pivots_mean_alt_start"] = float(np.nanmean(piv_alt))
    return out


def _cold(k, kernel, calls, simplex, rounds=3):
    """The same split with each window timed once per round, the windows in sequence (best of
    ``rounds``): as in a stream, where the branch predictor has not seen the window's data (a
    window repeated 20 times trains it; data-dependent branches are most of a pivot's cost
    then). Also the kernel on the windows certified by prediction."""
    def once(f, *a):
        t0 = time.perf_counter_ns()
        f(*a)
        return (time.perf_counter_ns() - t0) / 1e3

    starts = []
    for args, _, _ in simplex:
        Phi, PhiT, _, r, x_guess, _, x_alt, use_alt, pref = args[:9]
        score = np.empty(Phi.shape[0])
        k._res_t(PhiT, r, x_alt if use_alt else x_guess, score)
        starts.append(fit_score(score, inverse_row_norms(Phi)))
    predicted = [c[0] for c in calls if c is not None and c[1][0] == k.PREDICTED]
    t = np.full((4, len(simplex)), np.inf)
    t_pred = np.full(len(predicted), np.inf)
    pivots = np.zeros(len(simplex))
    for _ in range(rounds):
        for j, ((args, _, _), score) in enumerate(zip(simplex, starts, strict=True)):
            Phi, PhiT, pert, r = args[:4]
            pref, iopt, fopt = args[8], args[9], args[10]
            m, n = Phi.shape
            t[0, j] = min(t[0, j], once(kernel, *args))
            basis = np.empty(n, np.int64)
            t[1, j] = min(t[1, j], once(k._pick_basis, Phi, score, pref, basis))
            w = np.empty(m)
            t0 = time.perf_counter_ns()
            pivots[j] = k._dual_simplex2(Phi, PhiT, r, pert, basis, iopt[0], fopt[1], w)[1]
            t[2, j] = min(t[2, j], (time.perf_counter_ns() - t0) / 1e3)
        for j, args in enumerate(predicted):
            t_pred[j] = min(t_pred[j], once(kernel, *args))
    if not simplex:
        return {}
    out = {"cold_kernel_median_us": float(np.median(t[0])),
           "cold_dual_simplex_median_us": float(np.median(t[2])),
           "cold_per_pivot_us": float(np.median(t[2] / np.maximum(pivots, 1))),
           "cold_start_basis_median_us": float(np.median(t[1]))}
    out["cold_rest_median_us"] = (out["cold_kernel_median_us"] - out["cold_dual_simplex_median_us"]
                                  - out["cold_start_basis_median_us"])
    if predicted:
        out["cold_kernel_predicted_median_us"] = float(np.median(t_pred))
    return out


def _start_pivots(k, simplex):
    """Mean pivots of the dual simplex on the simplex windows from the basis picked (with the
    kernel's candidates) by the residuals of each start point: the propagated generic vertex
    (``x_alt``, where the kernel had one), the exact-fit track's prediction (``x_guess``, where
    it had one) and IRLS from least squares."""
    piv = {"vertex": [], "prediction": [], "irls": []}
    for args, _, _ in simplex:
        Phi, PhiT, pert, r, x_guess, use_guess, x_alt, use_alt, pref, iopt, fopt = args[:11]
        m, n = Phi.shape
        points = {}
        if use_alt:
            points["vertex"] = x_alt
        if use_guess:
            points["prediction"] = x_guess
        x = np.empty(n)
        if k.irls_fast(PhiT, r, iopt[1], x, np.empty((n, n)), np.empty((n, n)), np.empty(m),
                       np.empty(m)):
            points["irls"] = x
        for name, point in points.items():
            score = np.empty(m)
            k._res_t(PhiT, r, point, score)
            basis = np.empty(n, np.int64)
            if k._pick_basis(Phi, fit_score(score, inverse_row_norms(Phi)), pref, basis):
                ok, p = k._dual_simplex2(Phi, PhiT, r, pert, basis, iopt[0], fopt[1], np.empty(m))
                if ok:
                    piv[name].append(p)
    out = {}
    for name, p in piv.items():
        out[f"start_{name}_windows"] = len(p)
        if p:
            out[f"start_{name}_pivots_mean"] = float(np.mean(p))
    return out


def _warm_basis(k, calls, p):
    """How far apart consecutive optima are, and what the previous optimal basis gives as a
    start: on each simplex window whose predecessor was one, the previous basis's rows that stay
    in the window, how many of them are in the new optimum, and the pivots from the start basis
    picked with and without the candidates (``next_rows``)."""
    from secest.decoders._lad_numpy import next_rows

    kept, shared, piv_with, piv_without, same = [], [], [], [], 0
    prev = None
    none = np.empty(0, np.int64)
    for c in calls:
        if c is None:
            prev = None
            continue
        args, out, basis = c
        Phi, PhiT, pert, r, x_guess, _, x_alt, use_alt, _, iopt, fopt = args[:11]
        m, n = Phi.shape
        if out[0] == k.SIMPLEX and use_alt and prev is not None:
            stay = {int(b) - p for b in prev if b >= p}
            kept.append(len(stay))
            shared.append(len(stay & {int(b) for b in basis}))
            score = np.empty(m)
            k._res_t(PhiT, r, x_alt, score)
            score = fit_score(score, inverse_row_norms(Phi))
            starts = []
            for pref in (none, next_rows(prev, p)):
                b = np.empty(n, np.int64)
                k._pick_basis(Phi, score, pref, b)
                w = np.empty(m)
                starts.append(b.copy())
                (piv_with if pref.size else piv_without).append(
                    k._dual_simplex2(Phi, PhiT, r, pert, b, iopt[0], fopt[1], w)[1])
            prev_rows = next_rows(prev, p)[: len(stay)]
            same += set(prev_rows.tolist()) <= set(starts[0].tolist())
        prev = basis if out[0] == k.SIMPLEX else None
    if not kept:
        return {}
    return {"consecutive_simplex_windows": len(kept),
            "previous_basis_rows_kept_mean": float(np.mean(kept)),
            "of_them_in_new_optimum_mean": float(np.mean(shared)),
            "score_start_holds_previous_basis": int(same),
            "pivots_mean_score_start": float(np.mean(piv_without)),
            "pivots_mean_with_candidates": float(np.mean(piv_with))}


def against(other_src: str, rounds: int = 7) -> dict:
    """In-process A/B of this checkout's window kernel and another's (``other_src``: its
    ``src`` directory, copied and imported under another name): the kernel calls of
    ``bench.bench_streaming``'s T = 46 streams (1 000 windows, captured through the front end)
    timed cold, each window once per round in sequence, the two kernels' rounds alternating,
    best of ``rounds``. Medians by the kernel's path and for the windows with ``x_alt`` whose
    guess is no exact fit (snapped), and how many windows end with the same (code, pivots,
    zeros) in both (each window's workspaces as long as the longer checkout's need); the
    ``_paired_ratio``: the median over the windows of this kernel's time over the other's.
    (``bench.ab_step`` compares the Python around the compiled streaming step in two
    processes; this, the window kernel itself by path, in one.)"""
    import atexit
    import importlib
    import shutil
    import sys
    import tempfile
    from pathlib import Path

    from .bench_streaming import T_RANDOM, bench_streams

    tmp = tempfile.mkdtemp()
    atexit.register(shutil.rmtree, tmp, True)  # the copy (and its numba cache) at exit
    # without its numba cache: kernels compiled as ``secest`` would define the same symbols as
    # this checkout's, and this checkout's kernels would then call the other's helpers
    shutil.copytree(Path(other_src) / "secest", Path(tmp) / "secest_other",
                    ignore=shutil.ignore_patterns("__pycache__"))
    sys.path.insert(0, tmp)
    other = importlib.import_module("secest_other.decoders.fast")._load_numba()
    k = fastmod._load_numba()
    if k is None or other is None:
        raise SystemExit("numba is not installed: pip install 'secest[fast]'")
    calls = []
    orig = k.window_kernel

    def capture(*a):
        calls.append([x.copy() if isinstance(x, np.ndarray) else x for x in a])
        return orig(*a)

    k.window_kernel = capture
    try:
        for system, Ys in bench_streams():
            stream = secest.StreamingDecoder(system, T_RANDOM)
            stream._step = None  # the front end: one Python-level kernel call a window
            for y in Ys:
                stream.update(y)
    finally:
        k.window_kernel = orig
    for a in calls:  # the workspaces (wf, wi) long enough for either checkout's kernel
        m, n = a[0].shape
        for j, need in zip((17, 18), np.maximum(k.work_sizes(m, n), other.work_sizes(m, n)),
                           strict=True):
            if a[j].shape[0] < need:
                a[j] = np.concatenate([a[j], np.zeros(need - a[j].shape[0], a[j].dtype)])
    kernels = (other.window_kernel, orig)
    for a in calls[:3]:  # compiled before timing
        for kern in kernels:
            kern(*a)
    t = np.full((2, len(calls)), np.inf)
    outs = [[None] * len(calls), [None] * len(calls)]
    for rnd in range(rounds):
        for j in (0, 1) if rnd % 2 == 0 else (1, 0):
            for i, a in enumerate(calls):
                t0 = time.perf_counter_ns()
                outs[j][i] = kernels[j](*a)
                t[j, i] = min(t[j, i], (time.perf_counter_ns() - t0) / 1e3)
    code = np.array([o[0] for o in outs[1]])
    snapped = np.array([bool(a[7]) and int((np.abs(a[3] - a[0] @ a[4])
                                            <= 1e-9 * np.abs(a[3]).max()).sum()) <= a[0].shape[1]
                        for a in calls])
    out = {"windows": len(calls),
           "same_code_pivots_zeros": int(sum(a == b for a, b in zip(*outs, strict=True)))}
    for name, sel in (("all", code >= 0), ("simplex", code == k.SIMPLEX),
                      ("predicted", code == k.PREDICTED), ("alt_snapped", snapped)):
        out[f"{name}_windows"] = int(sel.sum())
        if sel.any():
            out[f"{name}_other_median_us"] = float(np.median(t[0][sel]))
            out[f"{name}_this_median_us"] = float(np.median(t[1][sel]))
            out[f"{name}_paired_ratio"] = float(np.median(t[1][sel] / t[0][sel]))
    out.update(_batch_against(other, k, bench_streams(), T_RANDOM, 3 * rounds))
    return out


def _batch_against(other, k, streams, T, rounds) -> dict:
    """The two checkouts' one-thread batch kernels (``batch_kernel``: the shift guess and the
    start's candidates, which the window A/B above feeds both the same) on each stream's sliding
    windows, in turn within each round: the pivots of their simplex windows, whether every
    ``‖Ê‖₁`` agrees to 1e-9, and the median over rounds of this checkout's batch time over the
    other's (``batch_paired_ratio``)."""
    from .__main__ import sliding_windows

    batches = []
    for system, Ys in streams:
        fl = secest.SecureDecoder(system, T, method="fast").method_for(None)
        W = np.asarray(sliding_windows(Ys, T), float)
        R = np.ascontiguousarray(W.reshape(W.shape[0], -1))
        batches.append((fl, R))

    def run(kern, fl, R):
        N, m = R.shape
        n = fl._Phi.shape[1]
        X, B = np.empty((N, n)), np.empty((N, n), np.int64)
        codes, piv, z = np.zeros(N, np.int64), np.empty(N, np.int64), np.empty(N, np.int64)
        fig = np.full((N, 6), np.inf)
        t0 = time.perf_counter_ns()
        kern.batch_kernel(fl._Phi, fl._PhiT, fl._pert, R, X, False, fl._shift, True, fl._iopt,
                          fl._fopt, fl._col_scale, X, np.empty((N, m)), np.empty((N, m)), B,
                          codes, piv, z, fig, fl._rinv)
        return time.perf_counter_ns() - t0, int(piv[codes == k.SIMPLEX].sum()), fig[:, 4]

    kernels = (other, k)
    first = [[run(kern, fl, R) for fl, R in batches] for kern in kernels]  # (compiles, too)
    ratio = []
    for rnd in range(rounds):
        t = [0, 0]
        for j in (0, 1) if rnd % 2 == 0 else (1, 0):
            t[j] = sum(run(kernels[j], fl, R)[0] for fl, R in batches)
        ratio.append(t[1] / t[0])
    same = all(np.allclose(a[2], b[2], rtol=1e-9, atol=0.0)
               for a, b in zip(*first, strict=True))
    return {"batch_other_simplex_pivots": sum(r[1] for r in first[0]),
            "batch_this_simplex_pivots": sum(r[1] for r in first[1]),
            "batch_same_objectives": int(same),
            "batch_paired_ratio": float(np.median(ratio))}


def cli(argv=None) -> int:
    """``python -m bench.profile_simplex [--starts] [--against <checkout>/src [--rounds 7]]``."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m bench.profile_simplex",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--starts", action="store_true",
                    help="also the pivots from every start the kernel could take")
    ap.add_argument("--against", metavar="SRC",
                    help="another checkout's src: an in-process A/B of the two kernels")
    ap.add_argument("--rounds", type=int, default=7, help="rounds of the A/B (default 7)")
    args = ap.parse_args(argv)
    result = against(args.against, args.rounds) if args.against else main(starts=args.starts)
    for key, val in result.items():
        print(f"{key:34s} {val:10.3f}" if key.endswith("ratio") else f"{key:34s} {val:10.1f}"
              if isinstance(val, float) else f"{key:34s} {val:10d}")
    return 0


if __name__ == "__main__":
    raise SystemExit(cli())
