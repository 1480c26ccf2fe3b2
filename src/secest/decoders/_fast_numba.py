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

This module holds IRLS, the witness, the certificate's figures, the window kernel, the batch
loops and the streaming step; the small dense kernels are in :mod:`._numba_linalg`, the dual
simplex in :mod:`._numba_simplex` (their names are re-exported here).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from . import _numba_cache  # noqa: F401  (before any cached kernel: one joint stamp)
from ._numba_linalg import (  # noqa: F401  (re-exported: bench/ and tests use them here)
    _FM,
    _TINY,
    _atv,
    _chol_solve,
    _cholesky,
    _gram_sel,
    _gram_weighted,
    _lu_inverse,
    _mul_t,
    _res_t,
)
from ._numba_simplex import (  # noqa: F401
    _dual_simplex2,
    _fit_basis,
    _long_step,
    _pick_basis,
    _weight_upto,
)

# return codes of window_kernel
FAILED, PREDICTED, SIMPLEX = 0, 1, 2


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
        # a Farkas certificate that no witness exists: hᵀλ > ‖Φ_Z λ‖₁ (FARKAS_RTOL = 1e-9)
        l1 = 0.0
        for i in range(m):
            l1 += abs(v[i]) if Z[i] else 0.0
        hl = 0.0
        hab = 0.0
        for a in range(n):
            hl += h[a] * lam[a]
            hab += abs(h[a] * lam[a])
        if hl > l1 + 1e-9 * (l1 + hab):
            return False, nz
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
def _count_zeros(res, ztol):
    """Rows fitted exactly: ``|res_i| ≤ ztol``."""
    nz = 0
    for i in range(res.shape[0]):
        if abs(res[i]) <= ztol:
            nz += 1
    return nz


@njit(cache=True)
def window_kernel(Phi, PhiT, perturb, r, x_guess, use_guess, x_alt, use_alt, pref, iopt, fopt,
                  col_scale, x, w, attack, basis, figs):
    """One window, certified inside: (code, pivots, zero_rows); fills x, w, attack, basis, figs.

    ``x_guess`` predicts an exact fit (many zero rows); ``x_alt``, when the prediction does not
    certify, picks the dual simplex's starting basis (its n best-fitted rows) instead of the
    prediction; every start basis takes the candidate rows ``pref`` first (empty: none; the
    previous optimal basis one step on). ``iopt = (max_pivots, irls_iters, newton_iters,
    block)``, ``fopt = (zero_rtol, bound_tol, cert_rtol)``. ``basis`` is filled on the simplex
    path (−1 otherwise). The certificate's figures (``figs``: reconstruction, dual
    infeasibility, bound violation, gap, then ``‖Ê‖₁`` and ``‖r‖∞`` when it has 6 entries) use
    ``certify_l1``'s formulas; the caller re-checks them.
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
    nz = _count_zeros(res, ztol)
    have_basis = False
    if nz <= n:  # the guess is not an exact fit: snap it to the vertex of its n best rows
        if not _pick_basis(Phi, np.abs(res), pref, basis):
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
        if not _pick_basis(Phi, np.abs(v), pref, basis):
            return FAILED, 0, 0
    elif not have_basis:
        # (among the zero rows of a degenerate vertex, the smallest residuals — rounding — pick
        # a start nearer the optimum than zero rows in index order)
        if not _pick_basis(Phi, np.abs(res), pref, basis):
            return FAILED, 0, 0
    # first on the perturbed program; if its optimum does not certify (a gap of the
    # perturbation's size), clean up without perturbation from the final basis, as HiGHS does
    pert = np.empty(m)
    piv = 0
    nz = 0
    for clean_up in range(2):
        for i in range(m):
            pert[i] = 0.0 if clean_up else perturb[i]
        ok, p = _dual_simplex2(Phi, PhiT, r, pert, basis, max_pivots, bound_tol, w)
        piv += p
        if not ok or not _fit_basis(Phi, r, basis, x, PB, work, Binv):
            return FAILED, piv, 0
        _res_t(PhiT, r, x, res)
        nz = _count_zeros(res, ztol)
        if _figures_ok(PhiT, r, x, w, col_scale, attack, figs, rtol, h):
            return SIMPLEX, piv, nz
        if nz > n:  # a degenerate final vertex whose basis dual rounding spoilt: the Z witness
            found, nz = _witness(Phi, PhiT, r, x, res, ztol, w, newton_iters, col_scale, Z, G, L,
                                 h, lam, g, FT, v, wz)
            if found and _figures_ok(PhiT, r, x, w, col_scale, attack, figs, rtol, h):
                return SIMPLEX, piv, nz
    return FAILED, piv, nz


@njit(cache=True)
def _next_rows(basis, block, m, out):
    """``_lad_numpy.next_rows`` into ``out``: the basis rows one step on, then the entering
    step's rows; returns how many."""
    c = 0
    for a in range(basis.shape[0]):
        if basis[a] >= block:
            out[c] = basis[a] - block
            c += 1
    for i in range(m - block, m):
        out[c] = i
        c += 1
    return c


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
def _batch_range(Phi, PhiT, perturb, R, X_guess, use_guess, A_shift, use_shift, iopt, fopt,
                 col_scale, X, W, E, Bases, codes, pivots, zeros, figures, lo, hi):
    """window_kernel over windows lo..hi−1 in order.

    With ``use_shift`` (consecutive windows of one trajectory are likely) each window's guess is
    the last exact fit propagated by ``A_shift`` (``Φ[p:] = Φ[:−p] A``) when that fits more than
    n rows exactly, else IRLS; a generic vertex's x propagated seeds the simplex's basis, its
    basis one step on (``block = iopt[3]`` rows a step) the candidates. A wrong guess only costs
    the test: every answer is certified the same way.
    """
    m, n = Phi.shape
    block = iopt[3]
    xt = np.empty(n)
    xa = np.empty(n)
    xg = np.empty(n)
    xs = np.empty(n)
    res = np.empty(m)
    pref = np.empty(n + max(block, 0), dtype=np.int64)
    none = pref[:0]
    npref = 0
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
            _propagate(A_shift, xt, xg)  # (an overflow fits no row: IRLS runs)
            xt[:] = xg
            _res_t(PhiT, r, xg, res)
            ztol = ztol_rel * max(np.abs(r).max(), _TINY)
            use = _count_zeros(res, ztol) > n
        ua = use_shift and have_a
        if ua:
            _propagate(A_shift, xa, xs)
        c, p, z = window_kernel(Phi, PhiT, perturb, r, xg, use, xs, ua,
                                pref[:npref] if ua else none, iopt, fopt, col_scale,
                                X[k], W[k], E[k], Bases[k], figures[k])
        codes[k] = c
        pivots[k] = p
        zeros[k] = z
        have_a = False
        npref = 0
        if c != FAILED:
            if z > n:
                xt[:] = X[k]
                have_t = True
            else:
                xa[:] = X[k]
                have_a = True
                if c == SIMPLEX and block > 0:
                    npref = _next_rows(Bases[k], block, m, pref)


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
def stream_step(Yb, y, ws, xs, bs, A, Phi, PhiT, perturb, iopt, fopt, col_scale, tol_abs,
                tol_rel, rescale_exp, x, w, attack, attacked, basis, figs):
    """One ``StreamingDecoder.update`` of a system without known inputs, compiled.

    ``y`` (p,) enters the ring buffer ``Yb`` (T, p) unless it holds an infinite entry
    (``NOT_FINITE``, nothing changed). If the window then has a missing entry, is all zero or
    lies beyond ``2**±rescale_exp`` the code is ``GENERAL`` and the caller decodes the shifted
    window through the front end. Otherwise the warm state — ``ws = (have_track, have_prev,
    prev_generic, have_basis)``, ``xs = (x_track, x_prev)``, ``bs`` the previous optimal basis
    (a generic vertex's) — is propagated by ``A`` into the guess, exactly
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
        xt[:] = tmp
    use_p = False
    if have_p and (not have_t or generic):
        use_p = _propagate(A, xp, tmp)
        xp[:] = tmp
    ws[0] = 1 if have_t else 0
    limit = s * 2.0**rescale_exp  # a guess off the data's scale would only overflow
    use_t = have_t and np.all(np.abs(xt) <= limit)  # (NaN: no guess)
    use_p = use_p and np.all(np.abs(xp) <= limit)
    pref = np.empty(n + p, dtype=np.int64)  # the previous optimal basis one step on
    npref = _next_rows(bs, p, m, pref) if ws[3] == 1 else 0
    if use_t:
        code, piv, zeros = window_kernel(Phi, PhiT, perturb, r, xt, True, xp, use_p and generic,
                                         pref[:npref], iopt, fopt, col_scale, x, w, attack,
                                         basis, figs)
    else:
        code, piv, zeros = window_kernel(Phi, PhiT, perturb, r, xp, use_p, xp, False,
                                         pref[:npref], iopt, fopt, col_scale, x, w, attack,
                                         basis, figs)
    if code == FAILED or not (figs[1] <= fopt[2] and figs[2] <= fopt[2] and figs[3] <= fopt[2]):
        return FAILED, piv, zeros
    # the warm state (StreamingDecoder._remember)
    ws[1] = 1
    ws[2] = 0
    ws[3] = 0
    xp[:] = x
    if zeros > n:
        ws[0] = 1
        xt[:] = x
    else:
        ws[2] = 1
        if code == SIMPLEX:
            ws[3] = 1
            bs[:] = basis
    tol = tol_abs if tol_abs >= 0.0 else tol_rel * max(figs[5], _TINY)
    for i in range(m):
        attacked[i] = abs(attack[i]) > tol
    return code, piv, zeros
