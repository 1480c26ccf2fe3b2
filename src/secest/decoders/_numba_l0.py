"""The l0 decoder's verification compiled (numba): refit, polish and the candidates' loop.

:meth:`secest.decoders.l0.L0` verifies a candidate ``x0`` by least-squares refits on the rows
it explains (``_refit``), polishes an answer found under Theorem 1 by deleted residuals
(``_polish``) and, in a level's search, verifies the leaf-test survivors one after another. In
numpy each least-squares solve, QR and SVD is a LAPACK call whose overhead dominates at the
window's size (a few hundred rows, ``n ≈ 10``); here the same steps run as one compiled call
per window: Householder QR of the selected rows (stored transposed, so the loops run along
contiguous memory), the triangular solve, the leverages ``h_j = ‖R⁻ᵀ φ_j‖²`` (the row norms
of any orthonormal basis of the rows' span, hence numpy's ``Q``'s), the residuals and the
per-step counts.

The numpy methods are the reference; these kernels take the same decisions with one exception
kept out of them: numpy decides rank by singular values (``lstsq``'s ``rcond``, ``full_rank``'s
``RANK_RTOL``), which the QR does not give. Each kernel certifies instead that the selected rows
have full rank, by ``σ_min/σ_max ≥ 1/(‖R‖_F ‖R⁻¹‖_F) > cert`` with ``cert`` above both numpy
thresholds; a stack it cannot certify makes the kernel return ``AMBIGUOUS`` and the caller
re-runs the numpy method, which then decides. Every threshold is an argument (none is a
compile-time constant of another module: an edit of :mod:`secest.decoders.l0` needs no
recompilation).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (before any cached kernel: one joint stamp)

__all__ = ["OK", "NONE", "AMBIGUOUS", "refit", "polish", "verify", "guess", "leaf_bound"]

#: the kernel's answer is in its output arrays
OK = 1
#: no explanation (``_refit`` returned None; ``verify``: no candidate explains the window)
NONE = 0
#: a selected stack could not be certified of full rank: run the numpy method
AMBIGUOUS = -1


@njit(cache=True)
def _predict(PhiT, x, pred):
    """``pred = Φ x`` (``PhiT`` = Φᵀ, rows contiguous)."""
    n, N = PhiT.shape
    for i in range(N):
        pred[i] = 0.0
    for j in range(n):
        xj = x[j]
        for i in range(N):
            pred[i] += PhiT[j, i] * xj


@njit(cache=True)
def _dot(a, b, m):
    """``Σ_{i < m} a_i b_i`` in four interleaved partial sums (no chain of dependent
    additions: four run at once)."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    i = 0
    while i + 4 <= m:
        s0 += a[i] * b[i]
        s1 += a[i + 1] * b[i + 1]
        s2 += a[i + 2] * b[i + 2]
        s3 += a[i + 3] * b[i + 3]
        i += 4
    while i < m:
        s0 += a[i] * b[i]
        i += 1
    return (s0 + s1) + (s2 + s3)


@njit(cache=True)
def _lstsq(PhiT, rows, m, r, AT, bt, R, Rinv, x):
    """Least squares on ``Φ[rows[:m]]``, ``r[rows[:m]]`` by Householder QR into ``x``.

    Returns the certified lower bound ``1/(‖R‖_F ‖R⁻¹‖_F)`` of ``σ_min/σ_max`` (0.0 at a
    breakdown: a zero column or pivot). ``R``/``Rinv`` hold the triangular factor and its
    inverse on return (used for the leverages). Needs ``m ≥ n``. (The reflections run on
    views that start at their first entry: loops from 0, which numba compiles without the
    negative-index check a loop from ``j`` keeps, twice as fast; the same operations.)
    """
    n = PhiT.shape[0]
    for j in range(n):
        for i in range(m):
            AT[j, i] = PhiT[j, rows[i]]
    for i in range(m):
        bt[i] = r[rows[i]]
    for j in range(n):
        L = m - j
        v = AT[j, j:m]
        s = _dot(v, v, L)
        norm = math.sqrt(s)
        if norm == 0.0:
            return 0.0
        a = v[0]
        alpha = -norm if a >= 0.0 else norm
        v0 = a - alpha
        v[0] = v0
        vn2 = s - a * a + v0 * v0
        beta = 2.0 / vn2
        for k in range(j + 1, n):
            w = AT[k, j:m]
            d = beta * _dot(v, w, L)
            for i in range(L):
                w[i] -= d * v[i]
            R[j, k] = w[0]
        b = bt[j:m]
        d = beta * _dot(v, b, L)
        for i in range(L):
            b[i] -= d * v[i]
        R[j, j] = alpha
        for k in range(j):
            R[j, k] = 0.0
    # R⁻¹ (upper triangular) by back substitution, column by column
    fr = 0.0
    fi = 0.0
    for c in range(n):
        for j in range(n):
            Rinv[j, c] = 0.0
        Rinv[c, c] = 1.0 / R[c, c]
        for j in range(c - 1, -1, -1):
            s = 0.0
            for k in range(j + 1, c + 1):
                s += R[j, k] * Rinv[k, c]
            Rinv[j, c] = -s / R[j, j]
        for j in range(c + 1):
            fr += R[j, c] * R[j, c]
            fi += Rinv[j, c] * Rinv[j, c]
    for j in range(n):
        s = 0.0
        for k in range(j, n):
            s += Rinv[j, k] * bt[k]
        x[j] = s
    if not (fi < np.inf) or fr == 0.0:
        return 0.0
    return 1.0 / math.sqrt(fr * fi)


@njit(cache=True)
def _classify(r, pred, cut, mask):
    """``mask = |r − pred| ≤ cut``; returns how many rows it holds."""
    m = 0
    for i in range(r.shape[0]):
        c = abs(r[i] - pred[i]) <= cut
        mask[i] = c
        m += c
    return m


@njit(cache=True)
def _count(clean, starts, counts):
    """``counts = (most inconsistent rows at one step, inconsistent rows in all)``."""
    N = clean.shape[0]
    S = starts.shape[0]
    worst = 0
    total = 0
    for s in range(S):
        stop = starts[s + 1] if s + 1 < S else N
        bad = 0
        for i in range(starts[s], stop):
            bad += not clean[i]
        total += bad
        if bad > worst:
            worst = bad
    counts[0] = worst
    counts[1] = total


@njit(cache=True)
def _workspace(n, N):
    """Scratch of the refit (``good``, ``rows``) and of :func:`_lstsq` (``AT, bt, R, Rinv``,
    the solution ``xn``) for ``N`` rows of ``n`` states."""
    return (np.zeros(N, np.bool_), np.empty(N, np.int64), np.empty((n, N)), np.empty(N),
            np.empty((n, n)), np.empty((n, n)), np.empty(n))


@njit(cache=True)
def _refit(PhiT, r, x_in, tol, schedule, max_iters, cert, starts, x, pred, clean, counts,
           good, rows, AT, bt, R, Rinv, xn):
    """:func:`refit` on the caller's workspace. Returns ``(code, factored)``: ``factored`` when
    ``R``/``Rinv`` are the QR of exactly the final clean rows (the polish's first stack)."""
    n, N = PhiT.shape
    for j in range(n):
        x[j] = x_in[j]
    last = schedule.shape[0] - 1
    have = False
    fresh = False  # R, Rinv factor the rows in good
    current = False  # pred = Φx for this x, and clean its rows within cut (held: m_cut)
    cut = tol
    m_cut = 0
    for it in range(max_iters):
        cut = schedule[min(it, last)] * tol
        _predict(PhiT, x, pred)
        same = have
        m_cut = 0
        for i in range(N):
            c = abs(r[i] - pred[i]) <= cut
            if c != good[i]:
                same = False
            clean[i] = c
            m_cut += c
        current = True
        if it >= last and same:
            break
        have = True
        fresh = False
        m = 0
        for i in range(N):
            good[i] = clean[i]
            if clean[i]:
                rows[m] = i
                m += 1
        if m < n:
            break
        if not _lstsq(PhiT, rows, m, r, AT, bt, R, Rinv, xn) > cert:
            return AMBIGUOUS, False
        fresh = True
        current = False
        for j in range(n):
            x[j] = xn[j]
    # the final prediction and rows within tol (those of the last pass when it was at tol)
    if not current:
        _predict(PhiT, x, pred)
    if not current or cut != tol:
        m_cut = _classify(r, pred, tol, clean)
    if m_cut < n:
        return NONE, False
    _count(clean, starts, counts)
    if fresh:
        for i in range(N):
            if clean[i] != good[i]:
                fresh = False
                break
    return OK, fresh


@njit(cache=True)
def refit(PhiT, r, x_in, tol, schedule, max_iters, cert, starts, x, pred, clean, counts):
    """``L0._refit`` from ``x_in``: ``OK`` (the explanation in ``x, pred, clean, counts``),
    ``NONE`` (fewer than ``n`` rows within ``tol`` at the end) or ``AMBIGUOUS``."""
    n, N = PhiT.shape
    good, rows, AT, bt, R, Rinv, xn = _workspace(n, N)
    return _refit(PhiT, r, x_in, tol, schedule, max_iters, cert, starts, x, pred, clean,
                  counts, good, rows, AT, bt, R, Rinv, xn)[0]


@njit(cache=True)
def _polish(PhiT, r, tol, rounds, cert, starts, x, pred, clean, counts, factored, rows, AT, bt,
            R, Rinv, xn):
    """:func:`polish` on the caller's workspace; ``factored``: ``R``/``Rinv`` already factor
    the clean rows (the refit's last stack), so the first round needs no QR."""
    n, N = PhiT.shape
    keep = clean.copy()
    trial = np.empty(N, np.bool_)
    cl = np.empty(N, np.bool_)
    pn = np.empty(N)
    cn = np.empty(2, np.int64)
    h = np.empty(N)
    z = np.empty(N)
    for _ in range(rounds):
        m = 0
        for i in range(N):
            if keep[i]:
                rows[m] = i
                m += 1
        if not factored and (m < n or not _lstsq(PhiT, rows, m, r, AT, bt, R, Rinv, xn) > cert):
            return AMBIGUOUS
        factored = False  # the next round's rows are another stack
        # deleted residuals res_j / (1 − h_jj), h_jj = ‖R⁻ᵀ φ_j‖² = Σ_k (Σ_{j≤k} R⁻¹_jk φ_j)²,
        # for all the rows at once (loops along them, on the rows gathered into AT, which the
        # QR no longer needs): each h_jj's sums in the order of a row-by-row loop
        dropped = 0
        for i in range(N):
            trial[i] = keep[i]
        for j in range(n):
            for t in range(m):
                AT[j, t] = PhiT[j, rows[t]]
        for t in range(m):
            h[t] = 0.0
        for k in range(n):
            for t in range(m):
                z[t] = 0.0
            for j in range(k + 1):
                c = Rinv[j, k]
                g = AT[j]
                for t in range(m):
                    z[t] += c * g[t]
            for t in range(m):
                h[t] += z[t] * z[t]
        for t in range(m):
            i = rows[t]
            if abs((r[i] - pred[i]) / (1.0 - min(h[t], 1.0 - 1e-12))) > tol:
                trial[i] = False
                dropped += 1
        if dropped == 0:
            break
        m = 0
        for i in range(N):
            if trial[i]:
                rows[m] = i
                m += 1
        if m < n:
            break  # full_rank: fewer rows than states
        if not _lstsq(PhiT, rows, m, r, AT, bt, R, Rinv, xn) > cert:
            return AMBIGUOUS
        _predict(PhiT, xn, pn)
        _classify(r, pn, tol, cl)
        _count(cl, starts, cn)
        if cn[0] > counts[0]:
            break
        for i in range(N):
            keep[i] = trial[i] and cl[i]
            pred[i] = pn[i]
            clean[i] = cl[i]
        for j in range(n):
            x[j] = xn[j]
        counts[0] = cn[0]
        counts[1] = cn[1]
    return OK


@njit(cache=True)
def polish(PhiT, r, tol, rounds, cert, starts, x, pred, clean, counts):
    """``L0._polish`` of the explanation ``(x, pred, clean, counts)``, in place.

    Returns ``OK`` or ``AMBIGUOUS`` (the arrays then hold a partial polish: the caller keeps
    the explanation's own copy and polishes it in numpy).
    """
    n, N = PhiT.shape
    _, rows, AT, bt, R, Rinv, xn = _workspace(n, N)
    return _polish(PhiT, r, tol, rounds, cert, starts, x, pred, clean, counts, False, rows, AT,
                   bt, R, Rinv, xn)


@njit(cache=True)
def guess(PhiT, r, x_in, tol, schedule, max_iters, cert, starts, polish_within, rounds, x, pred,
          clean, counts, xp, pp, cp, cnp):
    """:func:`refit` from ``x_in`` into ``x, pred, clean, counts`` and, when that is an
    explanation with at most ``polish_within`` inconsistent rows per step, :func:`polish` of
    it into ``xp, pp, cp, cnp`` (its first round on the refit's own factorization). Returns
    ``(refit code, polish code)``, the polish's ``NONE`` when it did not run."""
    n, N = PhiT.shape
    good, rows, AT, bt, R, Rinv, xn = _workspace(n, N)
    code, factored = _refit(PhiT, r, x_in, tol, schedule, max_iters, cert, starts, x, pred,
                            clean, counts, good, rows, AT, bt, R, Rinv, xn)
    if code != OK or counts[0] > polish_within:
        return code, NONE
    xp[:] = x
    pp[:] = pred
    cp[:] = clean
    cnp[:] = counts
    return code, _polish(PhiT, r, tol, rounds, cert, starts, xp, pp, cp, cnp, factored, rows, AT,
                         bt, R, Rinv, xn)


@njit(cache=True)
def leaf_bound(L, rows, r, leaf_tol, slack, maybe):
    """The leaves that may pass the leaf test ``‖L_i r[rows_i]‖∞ ≤ leaf_tol`` however its sums
    are ordered, in order, into ``maybe`` (returns how many): all but those with a row of
    ``L_i`` whose ``|z| − slack · Σ_j |L_aj r_j| > leaf_tol`` (``slack`` above twice the
    rounding bound of an ``s``-term sum, so that no order of the sums can bring that row's
    ``|z|`` within ``leaf_tol``)."""
    N, k, s = L.shape
    count = 0
    for i in range(N):
        ok = True
        for a in range(k):
            z = 0.0
            b = 0.0
            for j in range(s):
                t = L[i, a, j] * r[rows[i, j]]
                z += t
                b += abs(t)
            if abs(z) - slack * b > leaf_tol:  # (NaN, from an overflow: not excluded)
                ok = False
                break
        if ok:
            maybe[count] = i
            count += 1
    return count


@njit(cache=True)
def verify(PhiT, r, tol, schedule, max_iters, cert, starts, level_q, cands, alive, x, pred,
           clean, counts):
    """The first leaf-test survivor (rows ``cands[i]``, in order, where ``alive[i]``) whose
    least-squares ``x`` refits to an explanation with at most ``level_q`` inconsistent rows per
    step: ``OK`` with it in ``x, pred, clean, counts`` (``alive`` cleared up to it), ``NONE``
    when none does, ``AMBIGUOUS`` where a stack is not certified (``alive`` then says which
    survivors remain to be verified, that one included)."""
    n, N = PhiT.shape
    good, rows, AT, bt, R, Rinv, xn = _workspace(n, N)
    x0 = np.empty(n)
    s = cands.shape[1]
    for c in range(cands.shape[0]):
        if not alive[c]:
            continue
        if not _lstsq(PhiT, cands[c], s, r, AT, bt, R, Rinv, x0) > cert:
            return AMBIGUOUS
        alive[c] = False
        for i in range(N):
            good[i] = False
        code = _refit(PhiT, r, x0, tol, schedule, max_iters, cert, starts, x, pred, clean,
                      counts, good, rows, AT, bt, R, Rinv, xn)[0]
        if code == AMBIGUOUS:
            alive[c] = True
            return AMBIGUOUS
        if code == OK and counts[0] <= level_q:
            return OK
    return NONE
