"""The compiled fast path's certificate side (numba): IRLS, the witness, the certificate's figures.

:func:`irls_fast` (the cold-start guess), :func:`_witness` (the refit on the zero rows and the
semismooth Newton search for a dual witness there, with its Farkas exit) and
:func:`_figures_ok` (``certify_l1``'s four figures): the numba copies of
:func:`secest.decoders._lad_numpy.irls`, :func:`~secest.decoders._lad_numpy.witness` and
:func:`secest.decoders.certificate.certificate_figures` (same steps, tested equal). ``Z`` (the
zero rows) is any integer or bool array: the window kernel carves it from its int workspace.
"""

from __future__ import annotations

from numba import njit

from . import _numba_cache  # noqa: F401  (before any cached kernel: one joint stamp)
from ._lad_numpy import ARMIJO, DAMPING_HALVINGS, FARKAS_RTOL, IRLS_FLOOR_RTOL, WITNESS_RTOL
from ._numba_linalg import (
    _FM,
    _TINY,
    _absmax,
    _atv,
    _atv2,
    _chol_solve,
    _cholesky,
    _gram,
    _gram_weighted,
    _mul_t,
    _res_t,
)

#: _witness's verdicts: none found (the search gave up), a witness found, none exists (Farkas)
NONE, FOUND, FARKAS = 0, 1, 2


@njit(cache=True)
def irls_fast(PhiT, r, iters, x, G, L, wts, res):
    """A few IRLS steps from least squares (the cold-start guess), Cholesky on the normal form."""
    n, m = PhiT.shape
    scale = max(_absmax(r), _TINY)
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
            wts[i] = 1.0 / max(abs(res[i]), IRLS_FLOOR_RTOL * scale)
    return True


@njit(cache=True)
def _zero_rows(res, ztol, Z, zi, v, wz, w):
    """The exact fit's zero rows ``|res_i| ≤ ztol``, in one branch-free pass (which rows fit is
    data, not a pattern the branch predictor learns): ``Z`` their mask, ``zi[:k]`` their
    indices in order; on Z ``v = res``, ``wz = 0``, off Z ``v = 0``, ``wz = −sign(res)``;
    ``w = sign(res)`` everywhere (the witness's values off Z). Returns k."""
    k = 0
    for i in range(res.shape[0]):
        ri = res[i]
        z = abs(ri) <= ztol
        s = 1.0 if ri > 0 else -1.0
        Z[i] = z
        zi[k] = i  # kept only when the row is a zero row: k moves on then
        k += 1 if z else 0
        v[i] = ri if z else 0.0
        wz[i] = 0.0 if z else -s
        w[i] = s
    return k


@njit(cache=True)
def _clip_free(v, wz, free):
    """``wz = clip(v, −1, 1)``, ``free = 1`` where ``v`` is strictly inside the box, else 0, over
    the zero rows' compacted values; returns the number of free rows. Branch-free (selects)."""
    nfree = 0
    for c in range(v.shape[0]):
        s = v[c]
        f = abs(s) < 1.0
        wz[c] = min(max(s, -1.0), 1.0)
        free[c] = 1.0 if f else 0.0
        nfree += 1 if f else 0
    return nfree


@njit(cache=True)
def _witness(Phi, PhiT, r, x, res, ztol, w, newton_iters, col_scale, Z, G, L, h, lam, g, FT, v,
             wz, vl, u, dl, zi, held):
    """Refit x on its zero rows Z and look for w_Z in the box with Φ_Zᵀw_Z = −Φ_Nᵀ sign(res_N).

    The witness is the projection of 0 onto {Φ_Zᵀw = h} ∩ [−1, 1]^Z, found by a semismooth
    Newton method on its dual: ``w = clip(Φ_Z λ)``, ``Φ_Zᵀ clip(Φ_Z λ) = h`` (the first step from
    λ = 0 is the minimum-norm dual; then Newton on the free rows, which releases as well as
    clamps, each step damped by Armijo's rule on the dual function). True when
    ``‖Φ_Zᵀw_Z − h‖∞ ≤ WITNESS_RTOL · col_scale``. Returns (status, zero_rows): status
    ``FOUND`` (w holds the witness), ``FARKAS`` (an iterate proved that none exists; v then
    holds Φλ of that iterate on Z, the direction the start pick reads) or ``NONE``; fills x
    (refitted), res and w.

    The zero rows are found in one pass (:func:`_zero_rows`) and Φ_Zᵀ is gathered once into
    ``FT`` (flat, n·m; used as (n, k)): the Gram matrix and every pass of the Newton steps run
    over the k zero rows, contiguous, without a mask. ``zi`` (int, m) holds their indices,
    ``held`` (m) which of them G holds (the free rows of the last factorisation).
    """
    m, n = Phi.shape
    nz = _zero_rows(res, ztol, Z, zi, v, wz, w)
    if nz <= n:
        return NONE, nz
    k = nz
    PZt = FT[: n * k].reshape(n, k)  # Φ_Zᵀ, contiguous
    for a in range(n):
        for c in range(k):
            PZt[a, c] = PhiT[a, zi[c]]
    _gram(PZt, G)
    if not _cholesky(G, L):
        return NONE, nz
    _atv2(PhiT, v, wz, g, h)  # g = Φ_Zᵀ res_Z, h = −Φ_Nᵀ sign(res_N)
    _chol_solve(L, g)  # refit on Z: x += (Φ_ZᵀΦ_Z)⁻¹ Φ_Zᵀ res_Z
    for a in range(n):
        x[a] += g[a]
        lam[a] = h[a]
    _res_t(PhiT, r, x, res)
    _chol_solve(L, lam)  # λ = (Φ_ZᵀΦ_Z)⁻¹ h: the minimum-norm dual is Φ_Z λ
    tol = WITNESS_RTOL * col_scale
    # on the zero rows, compacted: vz = Φ_Z λ, wzz = clip(vz), free (indicator), uz = Φ_Z δ; G is
    # updated by the rows that enter or leave the free set (held: all of Z so far), not rebuilt
    # (the witness found is checked exactly, not through G)
    vz = vl[:k]
    wzz = wz[:k]
    free = v[:k]
    uz = u[:k]
    for c in range(k):
        held[c] = 1.0
    for it in range(newton_iters + 1):
        # w_Z = clip(Φ_Z λ); g = Φ_Zᵀ w_Z − h; the free rows are those strictly inside the box
        _mul_t(PZt, lam, vz)
        # a Farkas certificate that no witness exists: hᵀλ > ‖Φ_Z λ‖₁ (beyond FARKAS_RTOL)
        l1 = 0.0
        for c in range(k):
            l1 += abs(vz[c])
        hl = 0.0
        hab = 0.0
        for a in range(n):
            hl += h[a] * lam[a]
            hab += abs(h[a] * lam[a])
        if hl > l1 + FARKAS_RTOL * (l1 + hab):
            for c in range(k):
                v[zi[c]] = vz[c]
            return FARKAS, nz
        nfree = _clip_free(vz, wzz, free)
        _atv(PZt, wzz, g)
        worst = 0.0
        for a in range(n):
            g[a] -= h[a]
            worst = max(worst, abs(g[a]))
        if worst <= tol:
            for c in range(k):
                w[zi[c]] = wzz[c]
            return FOUND, nz
        if it == newton_iters or nfree < n:
            return NONE, nz
        # Newton on the free rows F: (Φ_FᵀΦ_F) δ = g, λ ← λ − δ
        for c in range(k):
            dv = free[c] - held[c]
            if dv != 0.0:
                i = zi[c]
                for a in range(n):
                    pa = dv * Phi[i, a]
                    for b in range(n):
                        G[a, b] += pa * Phi[i, b]
                held[c] = free[c]
        if not _cholesky(G, L):
            return NONE, nz
        for a in range(n):
            dl[a] = g[a]
        _chol_solve(L, dl)  # δ
        _mul_t(PZt, dl, uz)  # Φ_Z δ
        hd = 0.0
        slope = 0.0
        for a in range(n):
            hd += h[a] * dl[a]
            slope += g[a] * dl[a]
        t = _damped_step(vz, uz, hd, slope)
        if t == 0.0:
            return NONE, nz
        for a in range(n):
            lam[a] -= t * dl[a]
    return NONE, nz


@njit(cache=True)
def _huber_sum(v, u, t):
    """``Σ ρ(v_i − t u_i)``, ``ρ(s) = s²/2`` for ``|s| ≤ 1``, ``|s| − 1/2`` beyond."""
    s = 0.0
    for i in range(v.shape[0]):
        a = abs(v[i] - t * u[i])
        s += 0.5 * a * a if a <= 1.0 else a - 0.5
    return s


@njit(cache=True)
def _damped_step(v, u, hd, slope):
    """``_lad_numpy._damped_step``: the first of 1, ½, …, ``2**−DAMPING_HALVINGS`` with
    Armijo's decrease (``ARMIJO``) of ψ along −δ; 0 when none. ψ at 0 and at the full step
    are summed in one pass (each in its own order: the same sums)."""
    psi0 = 0.0
    psi1 = 0.0
    for i in range(v.shape[0]):
        a = abs(v[i])
        psi0 += 0.5 * a * a if a <= 1.0 else a - 0.5
        a = abs(v[i] - u[i])
        psi1 += 0.5 * a * a if a <= 1.0 else a - 0.5
    if psi1 + hd <= psi0 - ARMIJO * slope:
        return 1.0
    t = 1.0
    for _ in range(DAMPING_HALVINGS):
        t *= 0.5
        if _huber_sum(v, u, t) + t * hd <= psi0 - ARMIJO * t * slope:
            return t
    return 0.0


@njit(cache=True)
def _figures_ok(PhiT, r, x, w, col_scale, attack, figs, rtol, dual):
    """attack = r − Φx and certify_l1's four figures into figs; True if all within rtol."""
    _res_t(PhiT, r, x, attack)
    return _figures(PhiT, r, w, col_scale, attack, figs, rtol, dual)


@njit(cache=True, fastmath=_FM)
def _figures(PhiT, r, w, col_scale, attack, figs, rtol, dual):
    """:func:`_figures_ok` for an ``attack`` that holds r − Φx already (the window kernel's
    residual: it is computed once)."""
    n, m = PhiT.shape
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
