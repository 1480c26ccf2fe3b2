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

This module holds the window kernel, its workspace and the batch loops; the small dense kernels
are in :mod:`._numba_linalg`, the dual simplex in :mod:`._numba_simplex`, IRLS, the witness and
the certificate's figures in :mod:`._numba_witness`, the one-call streaming update in
:mod:`._numba_stream` (their names are re-exported here: bench/ and tests use them here).

A window allocates nothing: its scratch is carved from a float and an int workspace
(:func:`work_sizes`) that the caller holds (one per decoder; the batch loops, one per thread).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from . import _numba_cache  # noqa: F401  (before any cached kernel: one joint stamp)
from ._numba_linalg import _TINY, _absmax, _res_t  # noqa: F401  (bench/ uses _res_t here)
from ._numba_share import MAX_WINDOWS, MIN_STEAL, runs, take  # noqa: F401  (fast.py's)
from ._numba_simplex import (  # noqa: F401
    _dual_simplex2,
    _dual_simplex_ws,
    _fit_basis,
    _long_step,
    _pick_basis,
    _pick_ws,
    _refit,
    _weight_upto,
    scratch_sizes,
)
from ._numba_witness import (  # noqa: F401
    FARKAS,
    FOUND,
    _clip_free,
    _count_zeros,
    _figures,
    _figures_ok,
    _witness,
    irls_fast,
)

# return codes of window_kernel
FAILED, PREDICTED, SIMPLEX = 0, 1, 2


@njit(cache=True)
def work_sizes(m, n):
    """Lengths of the float and int workspaces of :func:`window_kernel` for m rows, n columns."""
    sf, si = scratch_sizes(m, n)
    return 5 * m + n * m + 5 * n * n + 4 * n + sf, m + si


@njit(cache=True)
def _pick_by_fit(Phi, res, rinv, score, pref, basis, sf, si):
    """The start basis: ``pref`` first, then the rows nearest the point whose residuals are
    ``res`` (:func:`._numba_simplex._pick_ws` by ``|res_i| / ‖φ_i‖``, ``rinv`` = 1/‖φ_i‖,
    into ``score``: ``_lad_numpy.fit_score``)."""
    for i in range(res.shape[0]):
        score[i] = abs(res[i]) * rinv[i]
    return _pick_ws(Phi, score, pref, basis, sf, si)


@njit(cache=True)
def window_kernel(Phi, PhiT, perturb, r, x_guess, use_guess, x_alt, use_alt, pref, iopt, fopt,
                  col_scale, x, w, attack, basis, figs, wf, wi, rinv):
    """One window, certified inside: (code, pivots, zero_rows); fills x, w, attack, basis, figs.

    ``x_guess`` predicts an exact fit (many zero rows; one that is not is snapped to a vertex:
    of the rows nearest ``x_alt`` when given, which is then also the simplex's start, picked
    once); when the prediction does not certify,
    the dual simplex starts from the ``n`` rows nearest ``x_alt`` when given, else from the
    exact fit's zero rows a step along the failed witness's ``λ`` moves least, else from the
    rows nearest the guess (as ``_lad_numpy.solve_window``); every start basis takes the
    candidate rows ``pref`` first (empty: none; the previous optimal basis one step on).
    ``iopt = (max_pivots, irls_iters, newton_iters, block)``,
    ``fopt = (zero_rtol, bound_tol, cert_rtol)``. ``basis`` is filled on the simplex path (−1
    otherwise). The certificate's figures (``figs``: reconstruction, dual
    infeasibility, bound violation, gap, then ``‖Ê‖₁`` and ``‖r‖∞`` when it has 6 entries) use
    ``certify_l1``'s formulas; the caller re-checks them. ``wf``, ``wi``: the workspaces
    (:func:`work_sizes`), nothing else is allocated. ``rinv``: 1/‖φ_i‖ of each row (0 for a
    zero row; ``_lad_numpy.inverse_row_norms``), the start pick's scale.
    """
    m, n = Phi.shape
    max_pivots, irls_iters, newton_iters = iopt[0], iopt[1], iopt[2]
    zero_rtol, bound_tol, rtol = fopt[0], fopt[1], fopt[2]
    scale = max(_absmax(r), _TINY)
    ztol = zero_rtol * scale
    nn = n * n
    res = attack  # r − Φx of the current x: the answer's Ê when it certifies
    v = wf[:m]
    wz = wf[m : 2 * m]
    pert = wf[2 * m : 3 * m]
    o = 3 * m
    FT = wf[o : o + n * m]  # the witness's Φ_Zᵀ (flat: it is (n, k) for k zero rows)
    o += n * m
    PB = wf[o : o + nn].reshape(n, n)
    work = wf[o + nn : o + 2 * nn].reshape(n, n)
    Binv = wf[o + 2 * nn : o + 3 * nn].reshape(n, n)
    G = wf[o + 3 * nn : o + 4 * nn].reshape(n, n)
    L = wf[o + 4 * nn : o + 5 * nn].reshape(n, n)
    o += 5 * nn
    h = wf[o : o + n]
    lam = wf[o + n : o + 2 * n]
    g = wf[o + 2 * n : o + 3 * n]
    dl = wf[o + 3 * n : o + 4 * n]
    o += 4 * n
    vl = wf[o : o + m]
    u = wf[o + m : o + 2 * m]
    sf = wf[o + 2 * m :]  # the start pick's and the simplex's scratch
    Z = wi[:m]
    si = wi[m:]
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
    if nz <= n:  # the guess is not an exact fit: snap it to the vertex of its n best rows, or
        # of x_alt's when given (the simplex's start then: one pick serves both)
        if use_alt:
            _res_t(PhiT, r, x_alt, v)
        if not _pick_by_fit(Phi, v if use_alt else res, rinv, v, pref, basis, sf, si):
            return FAILED, 0, 0
        have_basis = True
        if not _fit_basis(Phi, r, basis, x, PB, work, Binv):
            return FAILED, 0, 0
        _res_t(PhiT, r, x, res)
    found, nz = _witness(Phi, PhiT, r, x, res, ztol, w, newton_iters, col_scale, Z, G, L, h, lam,
                         g, FT, v, wz, vl, u, dl, si, pert)
    if found == FOUND and _figures(PhiT, r, w, col_scale, res, figs, rtol, h):
        return PREDICTED, 0, nz
    have_inv = have_basis  # Binv: the snap's Φ_B⁻¹, of the start basis unless picked anew
    if use_alt:
        if not have_basis:  # (else the snap above took the rows nearest x_alt already)
            _res_t(PhiT, r, x_alt, v)
            if not _pick_by_fit(Phi, v, rinv, v, pref, basis, sf, si):
                return FAILED, 0, 0
    elif found == FARKAS:
        have_inv = False
        # the exact fit is not optimal, and λ (v = Φλ) is a direction that proves it: its zero
        # rows whose residual λ moves least (per unit of distance) first (_lad_numpy.farkas_score)
        for i in range(m):
            v[i] = abs(v[i]) * rinv[i] if Z[i] != 0 else np.inf
        if not _pick_ws(Phi, v, pref, basis, sf, si):
            return FAILED, 0, 0
    elif not have_basis:
        # (among the zero rows of a degenerate vertex, the smallest residuals — rounding — pick
        # a start nearer the optimum than zero rows in index order)
        if not _pick_by_fit(Phi, res, rinv, v, pref, basis, sf, si):
            return FAILED, 0, 0
    # first on the perturbed program; if its optimum does not certify (a gap of the
    # perturbation's size), clean up without perturbation from the final basis, as HiGHS does
    piv = 0
    nz = 0
    for clean_up in range(2):
        for i in range(m):
            pert[i] = 0.0 if clean_up else perturb[i]
        ok, p = _dual_simplex_ws(Phi, PhiT, r, pert, basis, max_pivots, bound_tol, w, PB, work,
                                 Binv, sf, si, have_inv and not clean_up)
        piv += p
        if not ok:
            return FAILED, piv, 0
        _refit(Phi, r, basis, Binv, x, v)  # x on the final basis, from the simplex's Φ_B⁻¹
        _res_t(PhiT, r, x, res)
        nz = _count_zeros(res, ztol)
        if _figures(PhiT, r, w, col_scale, res, figs, rtol, h):
            return SIMPLEX, piv, nz
        if nz > n:  # a degenerate final vertex whose basis dual rounding spoilt: the Z witness
            found, nz = _witness(Phi, PhiT, r, x, res, ztol, w, newton_iters, col_scale, Z, G, L,
                                 h, lam, g, FT, v, wz, vl, u, dl, si, pert)
            if found == FOUND and _figures(PhiT, r, w, col_scale, res, figs, rtol, h):
                return SIMPLEX, piv, nz
    return FAILED, piv, nz


@njit(cache=True)
def _next_rows(basis, block, out):
    """``_lad_numpy.next_rows`` into ``out``: the basis rows one step on; returns how many."""
    c = 0
    for a in range(basis.shape[0]):
        if basis[a] >= block:
            out[c] = basis[a] - block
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
def _batch_worker(Phi, PhiT, perturb, R, X_guess, use_guess, A_shift, use_shift, iopt, fopt,
                  col_scale, X, W, E, Bases, codes, pivots, zeros, figures, rinv, state, me,
                  min_steal):
    """window_kernel over the windows thread ``me`` takes (:func:`._numba_share.take`: its own
    run in order, then the back halves of others'), each answer's certificate re-checked here
    (its code FAILED unless ``figures[k, 1:4]`` are within ``fopt[2]``; ``figures`` (N, 6) also
    hold ``‖Ê‖₁`` and ``‖r‖∞``), inside the (parallel) loop rather than after it.

    With ``use_shift`` (consecutive windows of one trajectory are likely) each window's guess is
    the last exact fit propagated by ``A_shift`` (``Φ[p:] = Φ[:−p] A``) when that fits more than
    n rows exactly, else IRLS; a generic vertex's x propagated seeds the simplex's basis, its
    basis one step on (``block = iopt[3]`` rows a step) the candidates. A window that does not
    follow the one this thread decoded last (a run's first) starts cold. A wrong guess only
    costs the test: every answer is certified the same way.
    """
    m, n = Phi.shape
    block = iopt[3]
    xt = np.empty(n)
    xa = np.empty(n)
    xg = np.empty(n)
    xs = np.empty(n)
    res = np.empty(m)
    pref = np.empty(n, dtype=np.int64)  # the start's candidates (:func:`_next_rows`)
    nf, ni = work_sizes(m, n)
    wf = np.empty(nf)  # this thread's workspace
    wi = np.empty(ni, dtype=np.int64)
    none = pref[:0]
    npref = 0
    have_t = False
    have_a = False
    ztol_rel = fopt[0]
    last = -2
    while True:
        k = take(state, me, min_steal)
        if k < 0:
            return
        if k != last + 1:  # a run's first window: nothing to carry
            have_t = False
            have_a = False
            npref = 0
        last = k
        r = R[k]
        use = use_guess
        if use_guess:
            for a in range(n):
                xg[a] = X_guess[k, a]
        elif use_shift and have_t:
            _propagate(A_shift, xt, xg)  # (an overflow fits no row: IRLS runs)
            xt[:] = xg
            _res_t(PhiT, r, xg, res)
            ztol = ztol_rel * max(_absmax(r), _TINY)
            use = _count_zeros(res, ztol) > n
        ua = use_shift and have_a
        if ua:
            _propagate(A_shift, xa, xs)
        c, p, z = window_kernel(Phi, PhiT, perturb, r, xg, use, xs, ua,
                                pref[:npref] if ua else none, iopt, fopt, col_scale,
                                X[k], W[k], E[k], Bases[k], figures[k], wf, wi, rinv)
        f = figures[k]
        if not (f[1] <= fopt[2] and f[2] <= fopt[2] and f[3] <= fopt[2]):
            c = FAILED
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
                    npref = _next_rows(Bases[k], block, pref)


@njit(cache=True, nogil=True)
def batch_kernel(Phi, PhiT, perturb, R, X_guess, use_guess, A_shift, use_shift, iopt, fopt,
                 col_scale, X, W, E, Bases, codes, pivots, zeros, figures, rinv):
    """window_kernel over the rows of R, one window after another (one core). Releases the GIL
    (its workspace is its own: :func:`_batch_worker`), so decoders on several Python threads
    decode at once; so does the parallel kernel below."""
    _batch_worker(Phi, PhiT, perturb, R, X_guess, use_guess, A_shift, use_shift, iopt, fopt,
                  col_scale, X, W, E, Bases, codes, pivots, zeros, figures, rinv,
                  runs(R.shape[0], 1), 0, MIN_STEAL)


@njit(cache=True, parallel=True, nogil=True)
def batch_kernel_parallel(Phi, PhiT, perturb, R, X_guess, use_guess, A_shift, use_shift, iopt,
                          fopt, col_scale, X, W, E, Bases, codes, pivots, zeros, figures, rinv,
                          chunks, min_steal):
    """The same on ``chunks`` of numba's threads, each starting on its own contiguous run of
    windows and taking the back half of the longest run left when done (:mod:`._numba_share`;
    a run is split while ``min_steal`` windows are left in it): which thread decodes a window,
    and so whether it starts warm, depends on timing."""
    state = runs(R.shape[0], chunks)
    for c in prange(chunks):
        _batch_worker(Phi, PhiT, perturb, R, X_guess, use_guess, A_shift, use_shift, iopt, fopt,
                      col_scale, X, W, E, Bases, codes, pivots, zeros, figures, rinv, state, c,
                      min_steal)
