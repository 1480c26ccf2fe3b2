"""``python -m bench.pivot_rules``: could the streaming l1 decoder's dual simplex take fewer
pivots? What other leaving-row rules and other starts would give, on the windows it solves.

The windows are the simplex windows of ``bench.bench_streaming``'s T = 46 random-system streams
(the first ``--streams`` of its five; n = 10, p = 5, q = 2), each with the start basis the
decoder picks (captured from the numpy engine's ``dual_simplex``, the perturbed pass). On them:

* the pivots of the bounded dual simplex under each leaving-row rule — the decoder's dual
  steepest edge (``dse``, checked pivot for pivot against ``_lad_numpy.dual_simplex``), the
  largest violation (``dantzig``), and the largest dual-objective gain of the long step among
  the ``k`` best rows by steepest edge (``gain-k``; ``gain-all``: every violated row) — and
  whether each ends at the same optimal basis;
* for the decoder's start: how many of its rows are in the optimum, how many rows must enter
  at least (the optimum's rows not in the start), and how many rows enter and leave again;
* the pivots from the start picked (``fit_score``) after ``k`` IRLS steps from the start's
  vertex (a start nearer the optimum?);
* with numba: the time of the decoder's compiled simplex (``_dual_simplex_ws``) against a
  compiled ``gain-2`` and ``gain-3`` (the same kernel but for the choice of the leaving row),
  each window in sequence, best of ``--rounds``, the rules alternating.

    .venv/bin/python -m bench.pivot_rules [--streams 3] [--steps 120] [--rounds 9]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import secest
from secest.decoders import _lad_numpy as L

from .bench_streaming import T_RANDOM, bench_streams


def capture(streams: int, steps: int) -> list[tuple]:
    """(Φ, r, perturbation, start basis) of each window's first (perturbed) simplex pass."""
    orig = L.dual_simplex
    out = []

    def spy(Phi, r0, perturb, basis, max_pivots):
        if np.any(perturb):
            out.append((Phi, r0.copy(), perturb.copy(), np.array(basis, dtype=np.int64)))
        return orig(Phi, r0, perturb, basis, max_pivots)

    L.dual_simplex = spy
    try:
        for system, Ys in bench_streams()[:streams]:
            stream = secest.StreamingDecoder(system, T_RANDOM, engine="numpy")
            for y in Ys[: steps + T_RANDOM - 1]:
                stream.update(y)
    finally:
        L.dual_simplex = orig
    return out


def _long_step(alpha, u, res, slack):
    """The bound-flipping ratio test as ``_lad_numpy.dual_simplex`` does it: (q, t_q, passed
    rows, gain of the dual objective along the step), or None."""
    cand = np.flatnonzero(u * alpha > 0.0)
    if cand.size == 0:
        return None
    t = np.maximum(res[cand] / alpha[cand], 0.0)
    order = np.argsort(t, kind="stable")
    w = 2.0 * np.abs(alpha[cand[order]])
    cum = np.cumsum(w)
    k = int(np.searchsorted(cum, slack, side="left"))
    if k >= cand.size:
        return None
    tq = float(t[order[k]])
    passed = cand[order[:k]]
    gain = slack * tq - float(np.sum(w[:k] * (tq - t[order[:k]])))
    return int(cand[order[k]]), tq, passed, gain


def dual_simplex(Phi, r0, perturb, basis, rule="dse", top=1, max_pivots=500, record=None):
    """The bounded dual simplex of ``_lad_numpy.dual_simplex`` (refactored every pivot: this
    counts pivots, it is not timed) with the leaving row chosen by ``rule``. Returns
    ``(pivots, final basis as a set, entered rows that left again)`` or None. ``record``: a
    list that gets each pivot's ``(d, α, u, res, slack)`` of the chosen row."""
    scale = max(float(np.abs(r0).max()), L._TINY)
    r = r0 + scale * perturb
    B = np.array(basis, dtype=np.int64)
    Binv = np.linalg.inv(Phi[B])
    res = r - Phi @ (Binv @ r[B])
    u = np.where(res >= 0.0, 1.0, -1.0)
    u[B] = 0.0
    res[B] = 0.0
    entered, left = [], []
    for pivot in range(max_pivots):
        wB = -(Binv.T @ (Phi.T @ u))
        viol = np.abs(wB) - 1.0
        dse = np.where(viol > L.BOUND_TOL, viol * viol / (Binv * Binv).sum(axis=0), 0.0)
        if dse.max() <= 0.0:
            again = sum(q in left[i + 1:] for i, q in enumerate(entered))
            return pivot, set(B.tolist()), again
        if rule == "dantzig":
            choices = [int(np.argmax(np.where(viol > L.BOUND_TOL, viol, 0.0)))]
        else:
            ranked = [int(a) for a in np.argsort(-dse, kind="stable") if dse[a] > 0.0]
            choices = ranked[:top] if rule == "gain" else ranked[:1]
        best = None
        for lv in choices:
            sigma = 1.0 if wB[lv] > 0 else -1.0
            d = -sigma * Binv[:, lv]
            alpha = Phi @ d
            alpha[B] = 0.0
            step = _long_step(alpha, u, res, viol[lv])
            if step is not None and (best is None or step[3] > best[0][3]):
                best = (step, lv, sigma)
        if best is None:
            return None
        (q, _, passed, _), lv, sigma = best
        if record is not None:
            d = -sigma * Binv[:, lv]
            alpha = Phi @ d
            alpha[B] = 0.0
            record.append((d, alpha, u.copy(), res.copy(), viol[lv]))
        u[passed] = -u[passed]
        entered.append(q)
        left.append(int(B[lv]))
        u[B[lv]] = sigma
        u[q] = 0.0
        B[lv] = q
        Binv = np.linalg.inv(Phi[B])
        res = r - Phi @ (Binv @ r[B])
        res[B] = 0.0
    return None


def irls_start(Phi, r, basis, steps):
    """The start ``fit_score`` picks after ``steps`` IRLS steps from the vertex of ``basis``."""
    scale = max(float(np.abs(r).max()), L._TINY)
    x = np.linalg.solve(Phi[basis], r[basis])
    for _ in range(steps):
        wts = 1.0 / np.maximum(np.abs(r - Phi @ x), L.IRLS_FLOOR_RTOL * scale)
        x = np.linalg.solve((Phi * wts[:, None]).T @ Phi, (Phi * wts[:, None]).T @ r)
    return L.pick_basis(Phi, L.fit_score(r - Phi @ x, L.inverse_row_norms(Phi)), None)


def timing(windows, rounds):
    """Median µs of the compiled simplex and of compiled gain-2 / gain-3 (None without numba)."""
    from secest.decoders import fast

    if fast._load_numba() is None:
        return None
    from ._pivot_gain import gain_simplex, run_kernel

    kinds = (("dse (the decoder's kernel)", 0), ("gain-2", 2), ("gain-3", 3))
    items = [(Phi, np.ascontiguousarray(Phi.T), r, pert, b) for Phi, r, pert, b in windows]
    best = np.full((len(kinds), len(items)), np.inf)
    pivots = np.zeros((len(kinds), len(items)))
    for _, top in kinds:  # compiled before timing
        (run_kernel if top == 0 else gain_simplex)(*items[0], top)
    for rnd in range(rounds):
        order = range(len(kinds)) if rnd % 2 == 0 else reversed(range(len(kinds)))
        for j in order:
            top = kinds[j][1]
            f = run_kernel if top == 0 else gain_simplex
            for i, it in enumerate(items):
                t0 = time.perf_counter_ns()
                p = f(*it, top)
                best[j, i] = min(best[j, i], time.perf_counter_ns() - t0)
                pivots[j, i] = p
    return [(name, float(np.median(best[j])) / 1e3, float(pivots[j].mean()))
            for j, (name, _) in enumerate(kinds)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.pivot_rules",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--streams", type=int, default=3)
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--rounds", type=int, default=9)
    args = ap.parse_args(argv)
    windows = capture(args.streams, args.steps)
    print(f"load average {os.getloadavg()[0]:.2f}; {len(windows)} simplex windows "
          f"(T = {T_RANDOM}, {args.streams} streams of {args.steps} windows)")
    ref = [L.dual_simplex(Phi, r, pert, b, 500) for Phi, r, pert, b in windows]
    record = []
    finals = [set(np.asarray(o[2]).tolist()) for o in ref]
    for rule, top in (("dse", 1), ("dantzig", 1), ("gain", 2), ("gain", 3), ("gain", 10)):
        outs = [dual_simplex(Phi, r, pert, b, rule, top, record=record if rule == "dse" else None)
                for Phi, r, pert, b in windows]
        ok = [o for o in outs if o is not None]
        same = sum(o is not None and o[1] == f for o, f in zip(outs, finals, strict=True))
        name = rule if rule != "gain" else f"gain-{'all' if top == 10 else top}"
        line = (f"  {name:9s} pivots mean {np.mean([o[0] for o in ok]):5.1f}, "
                f"same optimum {same}/{len(windows)}")
        if rule == "dse":
            agree = sum(o is not None and o[0] == rf[1] for o, rf in zip(outs, ref, strict=True))
            line += (f", pivots equal to _lad_numpy.dual_simplex's {agree}/{len(windows)}, "
                     f"rows that enter and leave again {np.mean([o[2] for o in ok]):.1f}")
        print(line)
    kept = [len(set(b.tolist()) & f) for (_, _, _, b), f in zip(windows, finals, strict=True)]
    print(f"  the decoder's start: {np.mean(kept):.1f} of its n rows in the optimum; at least "
          f"{np.mean([len(f) - k for f, k in zip(finals, kept, strict=True)]):.1f} rows must "
          "enter")
    for steps in (0, 2, 5, 8):
        piv = [dual_simplex(Phi, r, pert, irls_start(Phi, r, b, steps))
               for Phi, r, pert, b in windows]
        print(f"  start after {steps} IRLS steps from it: pivots mean "
              f"{np.mean([o[0] for o in piv if o is not None]):.1f}")
    times = timing(windows, args.rounds)
    if times is None:
        print("compiled timing: numba is not installed")
        return 0
    from ._pivot_gain import pivot_parts

    ratio, product = pivot_parts(windows[0][0], record, args.rounds)
    print(f"  of a pivot ({len(record)} recorded, each part in a compiled loop): the ratio test "
          f"{ratio:.2f} µs, Φd {product:.2f} µs")
    base = times[0][1]
    for name, med, piv in times:
        print(f"  compiled {name:27s} median {med:6.1f} µs  ({med / base:.2f}×), "
              f"pivots mean {piv:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
