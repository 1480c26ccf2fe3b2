"""The compiled dual simplex of the fast path (numba): start basis, long-step ratio test, pivots.

:func:`_pick_basis` (greedy independent rows by score), :func:`_fit_basis`, and the bounded dual
simplex on the LAD dual with the bound-flipping ratio test (:func:`_long_step`), priced by exact
dual steepest edge: the numba copy of :func:`secest.decoders._lad_numpy.pick_basis` and
:func:`~secest.decoders._lad_numpy.dual_simplex` (same steps, tested equal).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._numba_linalg import _FM, _TINY, _atv, _lu_inverse, _mul_t, _res_t


@njit(cache=True)
def _pick_basis(Phi, score, pref, basis):
    """Greedy: preferred rows in order, then rows by increasing score, kept if independent enough.

    The score buffer (the ``3n`` best-scored rows, sorted) is built only if the preferred rows do
    not already give ``n`` independent ones.
    """
    m, n = Phi.shape
    Q = np.zeros((n, n))
    v = np.empty(n)
    k = 0
    order = pref
    for pass_ in range(3):
        if pass_ == 1:
            kc = min(m, 3 * n)
            # the kc best-scored rows, sorted (insertion into a short sorted buffer)
            order = np.empty(kc, dtype=np.int64)
            keys = np.empty(kc)
            filled = 0
            for i in range(m):
                sc = score[i]
                if filled == kc and sc >= keys[kc - 1]:
                    continue
                pos = filled if filled < kc else kc - 1
                while pos > 0 and keys[pos - 1] > sc:
                    if pos < kc:
                        keys[pos] = keys[pos - 1]
                        order[pos] = order[pos - 1]
                    pos -= 1
                keys[pos] = sc
                order[pos] = i
                if filled < kc:
                    filled += 1
        elif pass_ == 2:  # the best-scored rows were dependent: try every row
            order = np.argsort(score, kind="mergesort")
        for c in range(order.size):
            i = order[c]
            if i < 0 or i >= m:
                continue
            already = False
            for a in range(k):
                if basis[a] == i:
                    already = True
            if already:
                continue
            norm0 = 0.0
            for j in range(n):
                v[j] = Phi[i, j]
                norm0 += v[j] * v[j]
            norm0 = np.sqrt(norm0)
            if norm0 == 0.0:
                continue
            for a in range(k):  # two rounds of Gram–Schmidt
                s = 0.0
                for j in range(n):
                    s += Q[a, j] * v[j]
                for j in range(n):
                    v[j] -= s * Q[a, j]
            for a in range(k):
                s = 0.0
                for j in range(n):
                    s += Q[a, j] * v[j]
                for j in range(n):
                    v[j] -= s * Q[a, j]
            nv = np.sqrt((v * v).sum())
            if nv <= 1e-4 * norm0:
                continue
            for j in range(n):
                Q[k, j] = v[j] / nv
            basis[k] = i
            k += 1
            if k == n:
                return True
    return False


@njit(cache=True)
def _fit_basis(Phi, r, basis, x, PB, work, Binv):
    n = Phi.shape[1]
    for a in range(n):
        for b in range(n):
            PB[a, b] = Phi[basis[a], b]
    if not _lu_inverse(PB, Binv, work):
        return False
    for a in range(n):
        s = 0.0
        for b in range(n):
            s += Binv[a, b] * r[basis[b]]
        x[a] = s
    return True

@njit(cache=True, fastmath=_FM)
def _weight_upto(ct, cw, nc, v):
    """Σ cw_j over the candidates with ct_j ≤ v (a branch-free pass the compiler vectorises)."""
    s = 0.0
    for j in range(nc):
        s += cw[j] if ct[j] <= v else 0.0
    return s


@njit(cache=True)
def _long_step(alpha, u, res, slack, ct, cw, ci, flips):
    """The bound-flipping ratio test by weighted selection, without sorting.

    Breakpoints ``t_j = max(res_j/α_j, 0)`` of the rows whose residual moves towards zero are
    passed in increasing ``t`` while their weights ``2|α_j|`` sum below ``slack``; the first that
    reaches it enters. The threshold ``t*`` is found by bisection over the candidates' own values
    (expected O(log candidates) branch-free weight passes: data-dependent branches, not flops,
    are what a pivot costs at this size). Returns ``(q, tq, F)``: ``flips[:F]`` are the rows
    passed, ``q`` enters at step ``tq``; ``q = −1`` when the weights never reach ``slack``.
    """
    m = alpha.shape[0]
    nc = 0
    total = 0.0
    for i in range(m):  # branch-free compaction of the candidates
        a = alpha[i]
        c = u[i] * a > 0.0  # u = 0 on the basis rows
        den = a if c else 1.0
        ct[nc] = max(res[i] / den, 0.0)
        wgt = 2.0 * abs(a)
        cw[nc] = wgt
        ci[nc] = i
        total += wgt if c else 0.0
        nc += 1 if c else 0
    if nc == 0 or total < slack:
        return -1, 0.0, 0
    lo = -1.0  # weight up to lo is below slack
    hi = np.inf  # weight up to hi reaches it
    start = 0
    for _ in range(4 * nc + 8):
        # a pivot strictly inside (lo, hi): the next candidate found from a rotating start
        v = -1.0
        for k in range(nc):
            j = start + k
            if j >= nc:
                j -= nc
            t = ct[j]
            if t > lo and t < hi:
                v = t
                start = j + 1 if j + 1 < nc else 0
                break
        if v < 0.0:
            break  # no candidate strictly inside: t* = hi
        if _weight_upto(ct, cw, nc, v) >= slack:
            hi = v
        else:
            lo = v
    # pass every candidate below t*; among those at t* (ties), in order until slack is reached
    F = 0
    acc = 0.0
    for j in range(nc):
        if ct[j] < hi:
            flips[F] = ci[j]
            F += 1
            acc += cw[j]
    for j in range(nc):
        if ct[j] == hi:
            acc += cw[j]
            if acc >= slack:
                return ci[j], hi, F
            flips[F] = ci[j]
            F += 1
    return -1, 0.0, 0


@njit(cache=True)
def _dual_simplex2(Phi, PhiT, r0, perturb, basis, max_pivots, bound_tol, w):
    """The bounded dual simplex (Barrodale–Roberts with long steps), allocation-light, priced by
    exact dual steepest edge (violation² over ‖Φ_B⁻¹ e_l‖²: n is small)."""
    m, n = Phi.shape
    scale = max(np.abs(r0).max(), _TINY)
    r = np.empty(m)
    for i in range(m):
        r[i] = r0[i] + scale * perturb[i]
    PB = np.empty((n, n))
    work = np.empty((n, n))
    Binv = np.empty((n, n))
    for a in range(n):
        for b in range(n):
            PB[a, b] = Phi[basis[a], b]
    if not _lu_inverse(PB, Binv, work):
        return False, 0
    x = np.zeros(n)
    for a in range(n):
        s = 0.0
        for b in range(n):
            s += Binv[a, b] * r[basis[b]]
        x[a] = s
    res = np.empty(m)
    _res_t(PhiT, r, x, res)
    u = np.empty(m)
    for i in range(m):
        u[i] = 1.0 if res[i] >= 0.0 else -1.0
    for a in range(n):
        u[basis[a]] = 0.0
        res[basis[a]] = 0.0
    g = np.zeros(n)  # g = Φᵀu
    _atv(PhiT, u, g)
    wB = np.empty(n)
    z = np.empty(n)
    d = np.empty(n)
    alpha = np.empty(m)
    cand = np.empty(m, dtype=np.int64)
    tc = np.empty(m)
    cw = np.empty(m)
    flips = np.empty(m, dtype=np.int64)
    for pivot in range(max_pivots + 1):
        lmax = -1
        best = 0.0
        for a in range(n):
            s = 0.0
            for b in range(n):
                s -= Binv[b, a] * g[b]
            wB[a] = s
            v = abs(s) - 1.0
            if v > bound_tol:
                nrm = 0.0
                for b in range(n):
                    nrm += Binv[b, a] * Binv[b, a]
                v = v * v / nrm
                if v > best:
                    best = v
                    lmax = a
        if lmax < 0:
            for i in range(m):
                w[i] = u[i]
            for a in range(n):
                w[basis[a]] = wB[a]
            return True, pivot
        if pivot == max_pivots:
            return False, pivot
        lv = lmax
        slack = abs(wB[lv]) - 1.0
        sigma = 1.0 if wB[lv] > 0 else -1.0
        for a in range(n):
            d[a] = -sigma * Binv[a, lv]
        _mul_t(PhiT, d, alpha)
        for a in range(n):
            alpha[basis[a]] = 0.0
        q, tq, F = _long_step(alpha, u, res, slack, tc, cw, cand, flips)
        if q < 0:
            return False, pivot
        for c in range(F):  # bound flips of the long step: u_j → −u_j, g −= 2 u_j φ_j
            j = flips[c]
            uj2 = 2.0 * u[j]
            for a in range(n):
                g[a] -= uj2 * Phi[j, a]
            u[j] = -u[j]
        if q < 0:
            return False, pivot
        for a in range(n):
            x[a] += tq * d[a]
        for i in range(m):
            res[i] -= tq * alpha[i]
        leaving = basis[lv]
        s = 0.0
        for a in range(n):
            s += Phi[leaving, a] * d[a]
        res[leaving] = -tq * s
        uq = u[q]
        for a in range(n):
            g[a] += sigma * Phi[leaving, a] - uq * Phi[q, a]
        u[leaving] = sigma
        u[q] = 0.0
        res[q] = 0.0
        basis[lv] = q
        if (pivot + 1) % 16 == 0:
            for a in range(n):
                for b in range(n):
                    PB[a, b] = Phi[basis[a], b]
            if not _lu_inverse(PB, Binv, work):
                return False, pivot + 1
            for a in range(n):
                s = 0.0
                for b in range(n):
                    s += Binv[a, b] * r[basis[b]]
                x[a] = s
            _res_t(PhiT, r, x, res)
            for a in range(n):
                res[basis[a]] = 0.0
        else:
            zmax = _TINY
            for b in range(n):
                s = 0.0
                for a in range(n):
                    s += Phi[q, a] * Binv[a, b]
                z[b] = s
                zmax = max(zmax, abs(s))
            zl = z[lv]
            if abs(zl) <= 1e-14 * zmax:
                return False, pivot + 1
            z[lv] -= 1.0
            for a in range(n):
                ca = Binv[a, lv] / zl
                for b in range(n):
                    Binv[a, b] -= ca * z[b]
    return False, max_pivots
