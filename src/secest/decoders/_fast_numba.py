"""Compiled copies of the fast path's numpy kernels (used only when numba is installed).

The algorithm of :mod:`secest.decoders._lad_numpy` — IRLS, the greedy basis choice, the
witness by semismooth Newton, the perturbed bounded dual simplex priced by dual steepest edge,
the certificate's figures — as loops that numba compiles, because at ``n = 10`` a pivot is a few
thousand flops and numpy's (or LAPACK's) per-call overhead would otherwise be all the time there
is. Same steps, same choices and tolerances (tested equal window by window); the differences are
how, not what: small solves are hand-written (Cholesky, Gauss–Jordan) to avoid allocation, the
ratio test selects instead of sorting (the same row enters), ``Φᵀu`` is updated, not recomputed.
Φ is read row-wise (``Phi``) and column-wise (``PhiT`` = Φᵀ, contiguous) so that the dense loops
vectorise. Nothing in here is trusted: every answer is certified (and the caller re-checks the
figures) before it is returned.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_TINY = np.finfo(np.float64).tiny

# return codes of window_kernel
FAILED, PREDICTED, SIMPLEX = 0, 1, 2


_FM = {"reassoc", "contract", "nsz", "arcp"}  # reassociation lets LLVM vectorise the dot products


@njit(cache=True)
def _res_t(PhiT, r, x, out):
    """out = r − Φx, from Φᵀ (n, m): a loop over the n columns the compiler vectorises."""
    n, m = PhiT.shape
    for i in range(m):
        out[i] = r[i]
    for a in range(n):
        xa = x[a]
        for i in range(m):
            out[i] -= PhiT[a, i] * xa


@njit(cache=True)
def _mul_t(PhiT, d, out):
    """out = Φd, from Φᵀ."""
    n, m = PhiT.shape
    for i in range(m):
        out[i] = 0.0
    for a in range(n):
        da = d[a]
        for i in range(m):
            out[i] += PhiT[a, i] * da


@njit(cache=True, fastmath=_FM)
def _atv(PhiT, v, out):
    """out = Φᵀv."""
    n, m = PhiT.shape
    for a in range(n):
        s = 0.0
        for i in range(m):
            s += PhiT[a, i] * v[i]
        out[a] = s


@njit(cache=True, fastmath=_FM)
def _gram_sel(PhiT, mask, G, FT):
    """G = Φ_Sᵀ Φ_S over the rows S where mask holds (full symmetric); FT is workspace (n, m)."""
    n, m = PhiT.shape
    k = 0
    for i in range(m):
        if mask[i]:
            for a in range(n):
                FT[a, k] = PhiT[a, i]
            k += 1
    for a in range(n):
        for b in range(a, n):
            s = 0.0
            for i in range(k):
                s += FT[a, i] * FT[b, i]
            G[a, b] = s
            G[b, a] = s


@njit(cache=True, fastmath=_FM)
def _gram_weighted(PhiT, wts, G):
    """G = Φᵀ diag(wts) Φ."""
    n, m = PhiT.shape
    for a in range(n):
        for b in range(a, n):
            s = 0.0
            for i in range(m):
                s += PhiT[a, i] * PhiT[b, i] * wts[i]
            G[a, b] = s
            G[b, a] = s


# -- small dense linear algebra without allocation (n ≈ 10: LAPACK's call overhead dominates) ----


@njit(cache=True)
def _lu_inverse(M, out, work):
    """out = M⁻¹ by Gauss–Jordan with partial pivoting (M is left intact). False if singular."""
    n = M.shape[0]
    for a in range(n):
        for b in range(n):
            work[a, b] = M[a, b]
            out[a, b] = 1.0 if a == b else 0.0
    big = 0.0
    for a in range(n):
        for b in range(n):
            big = max(big, abs(M[a, b]))
    for c in range(n):
        piv = c
        pv = abs(work[c, c])
        for a in range(c + 1, n):
            if abs(work[a, c]) > pv:
                pv = abs(work[a, c])
                piv = a
        if pv <= 1e-14 * big:
            return False
        if piv != c:
            for b in range(n):
                t = work[c, b]
                work[c, b] = work[piv, b]
                work[piv, b] = t
                t = out[c, b]
                out[c, b] = out[piv, b]
                out[piv, b] = t
        inv = 1.0 / work[c, c]
        for b in range(n):
            work[c, b] *= inv
            out[c, b] *= inv
        for a in range(n):
            if a != c:
                f = work[a, c]
                if f != 0.0:
                    for b in range(n):
                        work[a, b] -= f * work[c, b]
                        out[a, b] -= f * out[c, b]
    return True


@njit(cache=True)
def _cholesky(G, L):
    """Lower Cholesky factor of the SPD G (upper triangle read). False if not positive definite."""
    n = G.shape[0]
    tr = 0.0
    for a in range(n):
        tr = max(tr, G[a, a])
    for j in range(n):
        s = G[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if s <= 1e-13 * tr:
            return False
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = G[j, i]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return True


@njit(cache=True)
def _chol_solve(L, b):
    """b ← (L Lᵀ)⁻¹ b in place."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * b[k]
        b[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= L[k, i] * b[k]
        b[i] = s / L[i, i]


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


@njit(cache=True)
def irls_fast(PhiT, r, iters, x, G, L, wts, res):
    """A few IRLS steps from least squares (the cold-start guess), Cholesky on the normal form."""
    n, m = PhiT.shape
    scale = max(np.abs(r).max(), _TINY)
    for i in range(m):
        wts[i] = 1.0
    for it in range(iters + 1):
        _gram_weighted(PhiT, wts, G)
        for i in range(m):
            res[i] = wts[i] * r[i]
        _atv(PhiT, res, x)
        if not _cholesky(G, L):
            return False
        _chol_solve(L, x)
        if it == iters:
            break
        _res_t(PhiT, r, x, res)
        for i in range(m):
            wts[i] = 1.0 / max(abs(res[i]), 1e-12 * scale)
    return True


@njit(cache=True)
def _clip_free(Z, v, w, wz):
    """On Z: w = wz = clip(v, −1, 1), v ← 1 where strictly inside (free) else 0; off Z: wz = v = 0.

    Branch-free (selects): which rows are in Z and which clip is data, not a predictable pattern.
    Returns the number of free rows.
    """
    m = v.shape[0]
    nfree = 0
    for i in range(m):
        s = v[i]
        z = Z[i]
        c = min(max(s, -1.0), 1.0)
        f = z and abs(s) < 1.0
        w[i] = c if z else w[i]
        wz[i] = c if z else 0.0
        v[i] = 1.0 if f else 0.0
        nfree += 1 if f else 0
    return nfree


@njit(cache=True)
def _witness(Phi, PhiT, r, x, res, ztol, w, newton_iters, col_scale, Z, G, L, h, lam, g, FT, v,
             wz):
    """Refit x on its zero rows Z and look for w_Z in the box with Φ_Zᵀw_Z = −Φ_Nᵀ sign(res_N).

    The witness is the projection of 0 onto {Φ_Zᵀw = h} ∩ [−1, 1]^Z, found by a semismooth
    Newton method on its dual: ``w = clip(Φ_Z λ)``, ``Φ_Zᵀ clip(Φ_Z λ) = h`` (the first step from
    λ = 0 is the minimum-norm dual; then Newton on the free rows, which releases as well as
    clamps). True when ``‖Φ_Zᵀw_Z − h‖∞ ≤ 1e-10 · col_scale``. Returns (found, zero_rows); fills
    x (refitted), res and w.
    """
    m, n = Phi.shape
    nz = 0
    for i in range(m):
        Z[i] = abs(res[i]) <= ztol
        if Z[i]:
            nz += 1
            v[i] = res[i]
            wz[i] = 0.0
        else:
            v[i] = 0.0
            s = 1.0 if res[i] > 0 else -1.0
            w[i] = s
            wz[i] = -s
    if nz <= n:
        return False, nz
    _gram_sel(PhiT, Z, G, FT)
    if not _cholesky(G, L):
        return False, nz
    _atv(PhiT, v, g)  # Φ_Zᵀ res_Z
    _atv(PhiT, wz, h)  # h = −Φ_Nᵀ sign(res_N)
    _chol_solve(L, g)  # refit on Z: x += (Φ_ZᵀΦ_Z)⁻¹ Φ_Zᵀ res_Z
    for a in range(n):
        x[a] += g[a]
        lam[a] = h[a]
    _res_t(PhiT, r, x, res)
    _chol_solve(L, lam)  # λ = (Φ_ZᵀΦ_Z)⁻¹ h: the minimum-norm dual is Φ_Z λ
    tol = 1e-10 * col_scale
    # FT[0] marks the rows free in G (all of Z so far): G is updated by the rows that enter or
    # leave the free set, not rebuilt (the witness found is checked exactly, not through G)
    free = FT[0]
    for i in range(m):
        free[i] = 1.0 if Z[i] else 0.0
    for it in range(newton_iters + 1):
        # w_Z = clip(Φ_Z λ); g = Φ_Zᵀ w_Z − h; the free rows are those strictly inside the box
        _mul_t(PhiT, lam, v)
        nfree = _clip_free(Z, v, w, wz)
        _atv(PhiT, wz, g)
        worst = 0.0
        for a in range(n):
            g[a] -= h[a]
            worst = max(worst, abs(g[a]))
        if worst <= tol:
            return True, nz
        if it == newton_iters or nfree < n:
            return False, nz
        # Newton on the free rows F (v is their indicator now): (Φ_FᵀΦ_F) δ = g, λ ← λ − δ
        for i in range(m):
            dv = v[i] - free[i]
            if dv != 0.0:
                for a in range(n):
                    pa = dv * Phi[i, a]
                    for b in range(n):
                        G[a, b] += pa * Phi[i, b]
                free[i] = v[i]
        if not _cholesky(G, L):
            return False, nz
        _chol_solve(L, g)
        for a in range(n):
            lam[a] -= g[a]
    return False, nz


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


@njit(cache=True, fastmath=_FM)
def _figures_ok(PhiT, r, x, w, col_scale, attack, figs, rtol, dual):
    """attack = r − Φx and certify_l1's four figures into figs; True if all within rtol."""
    n, m = PhiT.shape
    _res_t(PhiT, r, x, attack)
    _atv(PhiT, w, dual)
    r_inf = _TINY
    r_one = 0.0
    e_one = 0.0
    rw = 0.0
    bound = 0.0
    for i in range(m):
        ar = abs(r[i])
        r_inf = max(r_inf, ar)
        r_one += ar
        e_one += abs(attack[i])
        rw += r[i] * w[i]
        bound = max(bound, abs(w[i]) - 1.0)
    r_one = max(r_one, _TINY)
    dmax = 0.0
    for a in range(n):
        dmax = max(dmax, abs(dual[a]))
    figs[0] = 0.0  # the attack is r − Φx as computed: Φx + Ê = r holds to its rounding
    figs[1] = dmax / max(col_scale, _TINY)
    figs[2] = bound
    figs[3] = abs(e_one - rw) / r_one
    if figs.shape[0] > 5:
        figs[4] = e_one  # the objective ‖Ê‖₁
        figs[5] = r_inf  # ‖r‖∞, the data's scale
    return figs[1] <= rtol and figs[2] <= rtol and figs[3] <= rtol


@njit(cache=True)
def window_kernel(Phi, PhiT, perturb, r, x_guess, use_guess, x_alt, use_alt, iopt, fopt, col_scale,
                  x, w, attack, basis, figs):
    """One window, certified inside: (code, pivots, zero_rows); fills x, w, attack, basis, figs.

    ``x_guess`` predicts an exact fit (many zero rows); ``x_alt``, when the prediction does not
    certify, picks the dual simplex's starting basis (its n best-fitted rows) instead of the
    prediction. ``iopt = (max_pivots, irls_iters, newton_iters)``, ``fopt = (zero_rtol,
    bound_tol, cert_rtol)``. ``basis`` is filled on the simplex path (−1 otherwise). The
    certificate's figures (``figs``: reconstruction, dual infeasibility, bound violation, gap,
    then ``‖Ê‖₁`` and ``‖r‖∞`` when it has 6 entries) use ``certify_l1``'s formulas; the caller
    re-checks them.
    """
    m, n = Phi.shape
    max_pivots, irls_iters, newton_iters = iopt[0], iopt[1], iopt[2]
    zero_rtol, bound_tol, rtol = fopt[0], fopt[1], fopt[2]
    scale = max(np.abs(r).max(), _TINY)
    ztol = zero_rtol * scale
    res = np.empty(m)
    PB = np.empty((n, n))
    work = np.empty((n, n))
    Binv = np.empty((n, n))
    Z = np.empty(m, dtype=np.bool_)
    G = np.empty((n, n))
    L = np.empty((n, n))
    h = np.empty(n)
    lam = np.empty(n)
    g = np.empty(n)
    FT = np.empty((n, m))
    v = np.empty(m)
    wz = np.empty(m)
    if use_guess:
        for a in range(n):
            x[a] = x_guess[a]
    elif not irls_fast(PhiT, r, irls_iters, x, G, L, v, res):
        return FAILED, 0, 0
    _res_t(PhiT, r, x, res)
    for a in range(n):
        basis[a] = -1
    nz = 0
    for i in range(m):
        if abs(res[i]) <= ztol:
            nz += 1
    have_basis = False
    no_pref = np.empty(0, dtype=np.int64)
    if nz <= n:  # the guess is not an exact fit: snap it to the vertex of its n best rows
        if not _pick_basis(Phi, np.abs(res), no_pref, basis):
            return FAILED, 0, 0
        have_basis = True
        if not _fit_basis(Phi, r, basis, x, PB, work, Binv):
            return FAILED, 0, 0
        _res_t(PhiT, r, x, res)
    found, nz = _witness(Phi, PhiT, r, x, res, ztol, w, newton_iters, col_scale, Z, G, L, h, lam,
                         g, FT, v, wz)
    if found and _figures_ok(PhiT, r, x, w, col_scale, attack, figs, rtol, h):
        return PREDICTED, 0, nz
    if use_alt:
        _res_t(PhiT, r, x_alt, v)
        if not _pick_basis(Phi, np.abs(v), no_pref, basis):
            return FAILED, 0, 0
    elif not have_basis:
        # (among the zero rows of a degenerate vertex, the smallest residuals — rounding — pick
        # a start nearer the optimum than zero rows in index order)
        if not _pick_basis(Phi, np.abs(res), no_pref, basis):
            return FAILED, 0, 0
    ok, piv = _dual_simplex2(Phi, PhiT, r, perturb, basis, max_pivots, bound_tol, w)
    if not ok:
        return FAILED, piv, 0
    if not _fit_basis(Phi, r, basis, x, PB, work, Binv):
        return FAILED, piv, 0
    _res_t(PhiT, r, x, res)
    nz = 0
    for i in range(m):
        if abs(res[i]) <= ztol:
            nz += 1
    if _figures_ok(PhiT, r, x, w, col_scale, attack, figs, rtol, h):
        return SIMPLEX, piv, nz
    if nz > n:  # a degenerate final vertex whose basis dual rounding spoilt: the Z witness
        found, nz = _witness(Phi, PhiT, r, x, res, ztol, w, newton_iters, col_scale, Z, G, L, h,
                             lam, g, FT, v, wz)
        if found and _figures_ok(PhiT, r, x, w, col_scale, attack, figs, rtol, h):
            return SIMPLEX, piv, nz
    # the perturbed program's optimum is not the unperturbed one (a gap of the perturbation's
    # size): clean up without perturbation from the final basis, as HiGHS does
    ok, piv2 = _dual_simplex2(Phi, PhiT, r, np.zeros(m), basis, max_pivots, bound_tol, w)
    piv += piv2
    if not ok or not _fit_basis(Phi, r, basis, x, PB, work, Binv):
        return FAILED, piv, 0
    _res_t(PhiT, r, x, res)
    nz = 0
    for i in range(m):
        if abs(res[i]) <= ztol:
            nz += 1
    if _figures_ok(PhiT, r, x, w, col_scale, attack, figs, rtol, h):
        return SIMPLEX, piv, nz
    if nz > n:
        found, nz = _witness(Phi, PhiT, r, x, res, ztol, w, newton_iters, col_scale, Z, G, L, h,
                             lam, g, FT, v, wz)
        if found and _figures_ok(PhiT, r, x, w, col_scale, attack, figs, rtol, h):
            return SIMPLEX, piv, nz
    return FAILED, piv, nz


@njit(cache=True)
def _batch_range(Phi, PhiT, perturb, R, X_guess, use_guess, A_shift, use_shift, iopt, fopt,
                 col_scale, X, W, E, Bases, codes, pivots, zeros, figures, lo, hi):
    """window_kernel over windows lo..hi−1 in order.

    With ``use_shift`` (consecutive windows of one trajectory are likely) each window's guess is
    the last exact fit propagated by ``A_shift`` (``Φ[p:] = Φ[:−p] A``) when that fits more than
    n rows exactly, else IRLS; a generic vertex's x propagated seeds the simplex's basis. A wrong
    guess only costs the test: every answer is certified the same way.
    """
    m, n = Phi.shape
    xt = np.empty(n)
    xa = np.empty(n)
    xg = np.empty(n)
    xs = np.empty(n)
    res = np.empty(m)
    have_t = False
    have_a = False
    ztol_rel = fopt[0]
    for k in range(lo, hi):
        r = R[k]
        use = use_guess
        if use_guess:
            for a in range(n):
                xg[a] = X_guess[k, a]
        elif use_shift and have_t:
            for a in range(n):
                s = 0.0
                for b in range(n):
                    s += A_shift[a, b] * xt[b]
                xg[a] = s
            for a in range(n):
                xt[a] = xg[a]
            _res_t(PhiT, r, xg, res)
            ztol = ztol_rel * max(np.abs(r).max(), _TINY)
            nz = 0
            for i in range(m):
                if abs(res[i]) <= ztol:
                    nz += 1
            use = nz > n
        ua = use_shift and have_a
        if ua:
            for a in range(n):
                s = 0.0
                for b in range(n):
                    s += A_shift[a, b] * xa[b]
                xs[a] = s
        c, p, z = window_kernel(Phi, PhiT, perturb, r, xg, use, xs, ua, iopt, fopt, col_scale,
                                X[k], W[k], E[k], Bases[k], figures[k])
        codes[k] = c
        pivots[k] = p
        zeros[k] = z
        have_a = False
        if c != FAILED:
            if z > n:
                for a in range(n):
                    xt[a] = X[k, a]
                have_t = True
            else:
                for a in range(n):
                    xa[a] = X[k, a]
                have_a = True


@njit(cache=True)
def batch_kernel(Phi, PhiT, perturb, R, X_guess, use_guess, A_shift, use_shift, iopt, fopt,
                 col_scale, X, W, E, Bases, codes, pivots, zeros, figures):
    """window_kernel over the rows of R, one window after another (one core)."""
    _batch_range(Phi, PhiT, perturb, R, X_guess, use_guess, A_shift, use_shift, iopt, fopt,
                 col_scale, X, W, E, Bases, codes, pivots, zeros, figures, 0, R.shape[0])


@njit(cache=True, parallel=True)
def batch_kernel_parallel(Phi, PhiT, perturb, R, X_guess, use_guess, A_shift, use_shift, iopt,
                          fopt, col_scale, X, W, E, Bases, codes, pivots, zeros, figures, chunks):
    """The same over ``chunks`` contiguous runs of windows, spread over numba's threads."""
    N = R.shape[0]
    for c in prange(chunks):
        lo = (N * c) // chunks
        hi = (N * (c + 1)) // chunks
        _batch_range(Phi, PhiT, perturb, R, X_guess, use_guess, A_shift, use_shift, iopt, fopt,
                     col_scale, X, W, E, Bases, codes, pivots, zeros, figures, lo, hi)


# -- one streaming update in one call -------------------------------------------------------------
#: stream_step's codes beyond window_kernel's: the caller decodes the (shifted) window itself
NOT_FINITE, GENERAL = -2, -1


@njit(cache=True)
def _propagate(A, x, out):
    """out = A x; False when it overflowed (then it is no guess)."""
    n = x.shape[0]
    for a in range(n):
        s = 0.0
        for b in range(n):
            s += A[a, b] * x[b]
        out[a] = s
    for a in range(n):
        if not np.isfinite(out[a]):
            return False
    return True


@njit(cache=True)
def stream_step(Yb, y, ws, xs, A, Phi, PhiT, perturb, iopt, fopt, col_scale, tol_abs, tol_rel,
                rescale_exp, x, w, attack, attacked, basis, figs):
    """One ``StreamingDecoder.update`` of a system without known inputs, compiled.

    ``y`` (p,) enters the ring buffer ``Yb`` (T, p) unless it holds an infinite entry
    (``NOT_FINITE``, nothing changed). If the window then has a missing entry, is all zero or
    lies beyond ``2**±rescale_exp`` the code is ``GENERAL`` and the caller decodes the shifted
    window through the front end. Otherwise the warm state — ``ws = (have_track, have_prev,
    prev_generic)``, ``xs = (x_track, x_prev)`` — is propagated by ``A`` into the guess, exactly
    as ``StreamingDecoder._guess`` does, ``window_kernel`` decodes (its code is returned; FAILED:
    the caller falls back to HiGHS and records that answer), the warm state is updated as
    ``StreamingDecoder._remember`` does, and ``attacked = |attack| > tol`` with ``tol = tol_abs``
    (or ``tol_rel · ‖r‖∞`` when ``tol_abs < 0``).
    """
    T, p = Yb.shape
    m, n = Phi.shape
    for j in range(p):
        if np.isinf(y[j]):
            return NOT_FINITE, 0, 0
    for k in range(T - 1):
        for j in range(p):
            Yb[k, j] = Yb[k + 1, j]
    for j in range(p):
        Yb[T - 1, j] = y[j]
    r = Yb.reshape(m)
    s = 0.0
    for i in range(m):
        v = r[i]
        if v != v:
            return GENERAL, 0, 0
        s = max(s, abs(v))
    if s == 0.0:
        return GENERAL, 0, 0
    e = math.frexp(s)[1]
    if e > rescale_exp or e < -rescale_exp:
        return GENERAL, 0, 0
    # the guess (StreamingDecoder._guess): the exact-fit track, and the generic vertex
    xt = xs[0]
    xp = xs[1]
    tmp = np.empty(n)
    have_t = ws[0] == 1
    have_p = ws[1] == 1
    generic = ws[2] == 1
    if have_t:
        have_t = _propagate(A, xt, tmp)
        for a in range(n):
            xt[a] = tmp[a]
    use_p = False
    if have_p and (not have_t or generic):
        use_p = _propagate(A, xp, tmp)
        for a in range(n):
            xp[a] = tmp[a]
    ws[0] = 1 if have_t else 0
    limit = s * 2.0**rescale_exp  # a guess off the data's scale would only overflow
    use_t = have_t
    if use_t:
        for a in range(n):
            if not abs(xt[a]) <= limit:
                use_t = False
    if use_p:
        for a in range(n):
            if not abs(xp[a]) <= limit:
                use_p = False
    if use_t:
        code, piv, zeros = window_kernel(Phi, PhiT, perturb, r, xt, True, xp, use_p and generic,
                                         iopt, fopt, col_scale, x, w, attack, basis, figs)
    else:
        code, piv, zeros = window_kernel(Phi, PhiT, perturb, r, xp, use_p, xp, False, iopt, fopt,
                                         col_scale, x, w, attack, basis, figs)
    if code == FAILED or not (figs[1] <= fopt[2] and figs[2] <= fopt[2] and figs[3] <= fopt[2]):
        return FAILED, piv, zeros
    # the warm state (StreamingDecoder._remember)
    ws[1] = 1
    ws[2] = 0
    for a in range(n):
        xp[a] = x[a]
    if zeros > n:
        ws[0] = 1
        for a in range(n):
            xt[a] = x[a]
    else:
        ws[2] = 1
    tol = tol_abs if tol_abs >= 0.0 else tol_rel * max(figs[5], _TINY)
    for i in range(m):
        attacked[i] = abs(attack[i]) > tol
    return code, piv, zeros
