"""The compiled dual simplex of the fast path (numba): start basis, long-step ratio test, pivots.

:func:`_pick_basis` (greedy independent rows by score), :func:`_fit_basis`, and the bounded dual
simplex on the LAD dual with the bound-flipping ratio test (:func:`_long_step`), priced by exact
dual steepest edge: the numba copy of :func:`secest.decoders._lad_numpy.pick_basis` and
:func:`~secest.decoders._lad_numpy.dual_simplex` (same steps, tested equal).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (before any cached kernel: one joint stamp)
from ._lad_numpy import INDEPENDENCE_RTOL, LU_RTOL, REFACTOR_EVERY
from ._numba_linalg import _FM, _TINY, _absmax, _atv, _lu_inverse, _mul_t, _res_t


@njit(cache=True)
def _independent(Phi, i, N, u, d):
    """Row ``i`` against the k rows taken, through ``N[:d]`` (d = n − k), an orthonormal basis
    of their orthogonal complement: True, and ``N[:d−1]`` the complement with row i taken too,
    when its part orthogonal to them, ``‖N φ_i‖``, is over ``INDEPENDENCE_RTOL`` of its norm:
    the numpy engine's test (Gram–Schmidt twice) in exact arithmetic, without its
    cancellation, in d dot products (few late in a pick, where most rows tried are dependent)
    instead of 2k. Taking the row reflects ``N[:d]`` (Householder, on the complement's
    coordinates) to turn its part onto the last one, dropped. ``u``: scratch of n."""
    n = Phi.shape[1]
    norm2 = 0.0
    for j in range(n):
        norm2 += Phi[i, j] * Phi[i, j]
    if norm2 == 0.0:
        return False
    t2 = 0.0
    for a in range(d):
        s = 0.0
        for j in range(n):
            s += N[a, j] * Phi[i, j]
        u[a] = s
        t2 += s * s
    nt = np.sqrt(t2)
    if nt <= INDEPENDENCE_RTOL * np.sqrt(norm2):
        return False
    # H = I − β w wᵀ, w = t + sign(t_last)‖t‖ e_last: H t = −sign(t_last)‖t‖ e_last
    last = d - 1
    u[last] += nt if u[last] >= 0.0 else -nt
    beta = 0.0
    for a in range(d):
        beta += u[a] * u[a]
    beta = 2.0 / beta
    for j in range(n):  # N[:d−1] ← (H N)[:d−1]
        c = 0.0
        for a in range(d):
            c += u[a] * N[a, j]
        c *= beta
        for a in range(last):
            N[a, j] -= c * u[a]
    return True


@njit(cache=True)
def _offer(Phi, i, N, u, basis, k):
    """Row ``i`` joins the ``k`` rows of ``basis`` unless it is one of them or depends on them
    (:func:`_independent`, ``N``: their complement): returns the new count."""
    for a in range(k):
        if basis[a] == i:
            return k
    if not _independent(Phi, i, N, u, Phi.shape[1] - k):
        return k
    basis[k] = i
    return k + 1


@njit(cache=True)
def scratch_sizes(m, n):
    """Float and int scratch of :func:`_pick_ws` and :func:`_dual_simplex_ws` for m rows and n
    columns (the window kernel carves them from its workspace)."""
    return max(n * n + n, 6 * m + 5 * n), max(m + 3 * n, 2 * m)


@njit(cache=True)
def _pick_basis(Phi, score, pref, basis):
    """:func:`_pick_ws` with its own scratch (for callers outside the window kernel)."""
    m, n = Phi.shape
    nf, ni = scratch_sizes(m, n)
    return _pick_ws(Phi, score, pref, basis, np.empty(nf), np.empty(ni, np.int64))


@njit(cache=True)
def _pick_ws(Phi, score, pref, basis, sf, si):
    """Greedy: the candidate rows ``pref`` first, then every row, each by increasing score (ties
    by index), kept if independent enough — the numpy engine's order and choices.

    The sorted order is produced in chunks of about the ``3n`` next best-scored rows (a value
    range of the scores found by bisection, collected and sorted), so that a pick that needs
    few rows sorts few, with no data-dependent branch over the whole window.
    ``sf``, ``si``: float and int scratch (:func:`scratch_sizes`; ``pref`` has at most m rows).
    """
    m, n = Phi.shape
    Q = sf[: n * n].reshape(n, n)  # the taken rows' orthogonal complement: all of Rⁿ at first
    for a in range(n):
        for j in range(n):
            Q[a, j] = 1.0 if a == j else 0.0
    u = sf[n * n : n * n + n]  # (:func:`_independent`'s scratch)
    k = 0
    # the candidates, valid and sorted by (score, index): insertion into a short list
    np_ = 0
    kc = min(m, 3 * n)
    if pref.size + m <= si.size:
        cand = si[: pref.size]
    else:  # more candidates than rows (duplicates): not from the scratch
        cand = np.empty(pref.size, dtype=np.int64)
    for c in range(pref.size):
        i = pref[c]
        if i < 0 or i >= m:
            continue
        sc = score[i]
        pos = np_
        while pos > 0 and (score[cand[pos - 1]] > sc
                           or (score[cand[pos - 1]] == sc and cand[pos - 1] > i)):
            cand[pos] = cand[pos - 1]
            pos -= 1
        cand[pos] = i
        np_ += 1
    for c in range(np_):
        k = _offer(Phi, cand[c], Q, u, basis, k)
        if k == n:
            return True
    # then every row in sorted order, a chunk at a time: the rows whose score lies in the next
    # value range (last, hi], kc/2 to kc of them (hi by bisection on the scores' values, one
    # branch-free count pass a step), collected branch-free, then sorted by (score, index).
    # Consecutive ranges are adjacent, so the chunks in turn are the stable sorted order.
    order = si[si.size - m :]
    smin, smax, fmax = _score_span(score)
    last = -np.inf
    c_last = 0.0  # rows with a score ≤ last
    done = 0
    while done < m and last < smax:
        hi = smax
        c_hi = _count_upto(score, hi)
        lo = last
        if c_hi - c_last > kc and hi == np.inf and fmax > last:
            c_f = _count_upto(score, fmax)  # the finite scores apart from the infinite ones
            if c_f - c_last >= kc // 2:
                hi, c_hi = fmax, c_f
            else:
                lo = fmax
        for _ in range(200):
            if c_hi - c_last <= kc or hi == np.inf:
                break
            t = _split(lo, hi, smin)
            if not (t > lo and t < hi):
                break  # ties: the chunk is what is left below hi
            ct = _count_upto(score, t)
            if ct - c_last >= kc // 2:
                hi, c_hi = t, ct
            else:
                lo = t
        filled = 0
        for i in range(m):  # the rows in (last, hi], branch-free
            sc = score[i]
            order[filled] = i
            filled += 1 if (sc > last) & (sc <= hi) else 0
        for c in range(1, filled):  # by (score, index): the collection is in index order
            i = order[c]
            sc = score[i]
            b = c
            while b > 0 and score[order[b - 1]] > sc:
                order[b] = order[b - 1]
                b -= 1
            order[b] = i
        for c in range(filled):
            k = _offer(Phi, order[c], Q, u, basis, k)
            if k == n:
                return True
        done += filled
        last = hi
        c_last = c_hi
    if done < m:  # rows no comparison reaches (a NaN score): the rest of the stable order
        full = np.argsort(score, kind="mergesort")
        for c in range(done, m):
            k = _offer(Phi, full[c], Q, u, basis, k)
            if k == n:
                return True
    return False


@njit(cache=True)
def _split(lo, hi, vmin):
    """The next bisection point of a bracket ``(lo, hi]`` over values of which ``vmin`` is the
    smallest: zero first when values are zero (``lo < 0``: ties of a degenerate vertex apart),
    geometric while the bracket spans more than a factor 4, else the midpoint. The caller
    stops when the point is not strictly inside (ties)."""
    a = lo if lo > vmin else vmin
    if a <= 0.0:
        return 0.0 if lo < 0.0 else hi * 2.0**-40
    if hi > 4.0 * a:
        return np.sqrt(a) * np.sqrt(hi)
    return 0.5 * (a + hi)


@njit(cache=True, fastmath={"reassoc", "nsz"})
def _count_upto(score, v):
    """How many scores are ≤ v (NaN never is): one branch-free pass."""
    c = 0.0
    for i in range(score.shape[0]):
        c += 1.0 if score[i] <= v else 0.0
    return c


@njit(cache=True)
def _score_span(score):
    """The smallest and the largest score, and the largest finite one (NaN skipped; -inf when
    there is none)."""
    lo = np.inf
    hi = -np.inf
    fhi = -np.inf
    for i in range(score.shape[0]):
        sc = score[i]
        lo = sc if sc < lo else lo
        hi = sc if sc > hi else hi
        f = sc if sc < np.inf else -np.inf
        fhi = f if f > fhi else fhi
    return lo, hi, fhi


@njit(cache=True)
def _fit_basis(Phi, r, basis, x, PB, work, Binv):
    n = Phi.shape[1]
    for a in range(n):
        for b in range(n):
            PB[a, b] = Phi[basis[a], b]
    if not _lu_inverse(PB, Binv, work):
        return False
    _inv_times(Binv, r, basis, x, False)
    return True


@njit(cache=True)
def _inv_times(Binv, r, basis, x, add):
    """x = Φ_B⁻¹ r_B, or x += it (``add``)."""
    for a in range(Binv.shape[0]):
        s = 0.0
        for b in range(Binv.shape[0]):
            s += Binv[a, b] * r[basis[b]]
        x[a] = s + x[a] if add else s


@njit(cache=True)
def _refit(Phi, r, basis, Binv, x, d):
    """:func:`_fit_basis`'s x from the simplex's final ``Binv`` (updates since the last
    refactorisation included) and one step of iterative refinement. ``d``: scratch of m."""
    n = Phi.shape[1]
    _inv_times(Binv, r, basis, x, False)
    for b in range(n):
        i = basis[b]
        s = r[i]
        for a in range(n):
            s -= Phi[i, a] * x[a]
        d[i] = s
    _inv_times(Binv, d, basis, x, True)


#: the long step sorts the breakpoints outright once at most this many are left in its bracket
STEP_SORT = 8


@njit(cache=True, fastmath=_FM, error_model="numpy")
def _breakpoints(alpha, u, res, ct, cw):
    """Every row's breakpoint ``ct_i = max(res_i/α_i, 0)`` and weight ``cw_i = 2|α_i|`` if it
    is a candidate (its residual moves towards zero: ``u_i α_i > 0``), else +inf and 0; returns
    the candidates' total weight. Selects, not branches: one vectorised pass (error_model numpy:
    a division by α_i = 0, a basis row's, is not raised; its value is unused)."""
    total = 0.0
    for i in range(alpha.shape[0]):
        a = alpha[i]
        c = u[i] * a > 0.0  # u = 0 on the basis rows
        q = res[i] / a
        t = q if q > 0.0 else 0.0
        ct[i] = t if c else np.inf
        wgt = 2.0 * abs(a)
        wgt = wgt if c else 0.0
        cw[i] = wgt
        total += wgt
    return total


@njit(cache=True, fastmath=_FM)
def _span(ct, cw):
    """The smallest and the largest candidate breakpoint (one vectorised pass)."""
    lo = np.inf
    hi = 0.0
    for j in range(ct.shape[0]):
        t = ct[j]
        lo = t if t < lo else lo
        tm = t if cw[j] > 0.0 else 0.0
        hi = tm if tm > hi else hi
    return lo, hi


@njit(cache=True, fastmath=_FM)
def _weight_upto(ct, cw, v):
    """Σ cw_j and the count of candidates over the rows with ct_j ≤ v (one vectorised pass;
    a non-candidate's +inf is never ≤ a finite v)."""
    s = 0.0
    c = 0.0
    for j in range(ct.shape[0]):
        le = ct[j] <= v
        s += cw[j] if le else 0.0
        c += 1.0 if le else 0.0
    return s, c


@njit(cache=True)
def _long_step(alpha, u, res, slack, ct, cw, P, flips):
    """The bound-flipping ratio test by weighted bisection, without sorting.

    Breakpoints ``t_j = max(res_j/α_j, 0)`` of the rows whose residual moves towards zero are
    passed in increasing ``(t, j)`` while their weights ``2|α_j|`` sum below ``slack``; the first
    that reaches it enters (the numpy engine's stable sort and running sum). Every row keeps its
    place in ``ct``/``cw`` (:func:`_breakpoints`: a non-candidate at +inf with weight 0), so
    that each pass over them is branch-free and vectorises: data-dependent branches, mispredicted
    on every new pivot, not flops, are what a pivot costs at this size (compacting the
    candidates into short arrays and picking each bisection's pivot by a scan were most of a
    pivot in a stream: docs/performance.md). The threshold is bracketed ``(lo, hi]`` — weight
    up to ``lo`` below the slack, up to ``hi`` reaching it — by bisection on the breakpoints' values
    (geometric while the bracket spans more than a factor 4, zero first when a breakpoint is
    zero), each step one weight-and-count pass, until at most ``STEP_SORT`` candidates are
    left inside; those are sorted by ``(t, j)`` and walked from the weight up to ``lo``.
    ``P``: int scratch of m. Returns ``(q, tq, F)``: ``flips[:F]`` are the rows passed, ``q``
    enters at step ``tq``; ``q = −1`` when the weights never reach ``slack``.
    """
    m = alpha.shape[0]
    total = _breakpoints(alpha, u, res, ct, cw)
    if not total >= slack or total == 0.0:
        return -1, 0.0, 0
    tmin, tmax = _span(ct, cw)
    lo, wlo, clo = -1.0, 0.0, 0.0  # the weight and count up to lo
    hi = tmax
    chi = _weight_upto(ct, cw, hi)[1]
    for _ in range(200):
        if chi - clo <= STEP_SORT:
            break
        v = _split(lo, hi, tmin)
        if not (v > lo and v < hi):
            break  # ties: what is left is sorted
        wv, cv = _weight_upto(ct, cw, v)
        if wv >= slack:
            hi, chi = v, cv
        else:
            lo, wlo, clo = v, wv, cv
    e = 0
    for j in range(m):  # the candidates up to hi, branch-free
        P[e] = j
        e += int((ct[j] <= hi) & (cw[j] > 0.0))
    F = 0
    k = 0
    for c in range(e):  # up to lo: passed; in (lo, hi]: sorted by (t, j) into P[:k]
        j = P[c]
        t = ct[j]
        if t <= lo:
            flips[F] = j
            F += 1
        else:
            b = k
            while b > 0 and ct[P[b - 1]] > t:
                P[b] = P[b - 1]
                b -= 1
            P[b] = j
            k += 1
    acc = wlo
    for c in range(k):
        j = P[c]
        acc += cw[j]
        if acc >= slack:
            return j, ct[j], F
        flips[F] = j
        F += 1
    return -1, 0.0, 0


@njit(cache=True)
def _dual_simplex2(Phi, PhiT, r0, perturb, basis, max_pivots, bound_tol, w):
    """:func:`_dual_simplex_ws` with its own scratch (for callers outside the window kernel)."""
    m, n = Phi.shape
    nf, ni = scratch_sizes(m, n)
    return _dual_simplex_ws(Phi, PhiT, r0, perturb, basis, max_pivots, bound_tol, w,
                            np.empty((n, n)), np.empty((n, n)), np.empty((n, n)),
                            np.empty(nf), np.empty(ni, np.int64), False)


@njit(cache=True)
def _dual_simplex_ws(Phi, PhiT, r0, perturb, basis, max_pivots, bound_tol, w, PB, work, Binv,
                     sf, si, have_inv):
    """The bounded dual simplex (Barrodale–Roberts with long steps), without allocation (``PB``,
    ``work``, ``Binv``: n × n, ``sf``/``si``: :func:`scratch_sizes`), priced by exact dual
    steepest edge (violation² over ‖Φ_B⁻¹ e_l‖²). ``have_inv``: ``Binv`` is the start's Φ_B⁻¹."""
    m, n = Phi.shape
    scale = max(_absmax(r0), _TINY)
    r = sf[:m]
    res = sf[m : 2 * m]
    u = sf[2 * m : 3 * m]
    alpha = sf[3 * m : 4 * m]
    tc = sf[4 * m : 5 * m]
    cw = sf[5 * m : 6 * m]
    o = 6 * m
    x = sf[o : o + n]
    g = sf[o + n : o + 2 * n]
    wB = sf[o + 2 * n : o + 3 * n]
    z = sf[o + 3 * n : o + 4 * n]
    d = sf[o + 4 * n : o + 5 * n]
    cand = si[:m]
    flips = si[m : 2 * m]
    for i in range(m):
        r[i] = r0[i] + scale * perturb[i]
    if have_inv:
        _inv_times(Binv, r, basis, x, False)
    elif not _fit_basis(Phi, r, basis, x, PB, work, Binv):  # Φ_B⁻¹ and x = Φ_B⁻¹ r_B
        return False, 0
    _res_t(PhiT, r, x, res)
    for i in range(m):
        u[i] = 1.0 if res[i] >= 0.0 else -1.0
    for a in range(n):
        u[basis[a]] = 0.0
        res[basis[a]] = 0.0
    _atv(PhiT, u, g)  # g = Φᵀu
    for pivot in range(max_pivots + 1):
        # w_B = −Φ_B⁻ᵀ g and the column norms² (z) a row of Φ_B⁻¹ at a time (vectorised; each
        # sum in its column's order), the leaving row by selects (which rows violate is data)
        wB[:] = 0.0
        z[:] = 0.0
        for b in range(n):
            gb = g[b]
            for a in range(n):
                t = Binv[b, a]
                wB[a] -= t * gb
                z[a] += t * t
        lmax = -1
        best = 0.0
        for a in range(n):
            v = abs(wB[a]) - 1.0
            q2 = v * v / max(z[a], _TINY)  # (z > 0 for an inverse; no division by an underflow)
            better = (v > bound_tol) & (q2 > best)
            lmax = a if better else lmax
            best = q2 if better else best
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
        if (pivot + 1) % REFACTOR_EVERY == 0:  # refactor: Φ_B⁻¹ and x afresh
            if not _fit_basis(Phi, r, basis, x, PB, work, Binv):
                return False, pivot + 1
            _res_t(PhiT, r, x, res)
            for a in range(n):
                res[basis[a]] = 0.0
        else:
            z[:] = 0.0  # z = φ_qᵀ Φ_B⁻¹, a row of Φ_B⁻¹ at a time
            for a in range(n):
                pa = Phi[q, a]
                for b in range(n):
                    z[b] += pa * Binv[a, b]
            zmax = _TINY
            for b in range(n):
                zmax = max(zmax, abs(z[b]))
            zl = z[lv]
            if abs(zl) <= LU_RTOL * zmax:
                return False, pivot + 1
            z[lv] -= 1.0
            for a in range(n):
                ca = Binv[a, lv] / zl
                for b in range(n):
                    Binv[a, b] -= ca * z[b]
    return False, max_pivots
