"""Small dense kernels of the compiled fast path, without allocation (numba).

Products with Φ read column-wise (``PhiT`` = Φᵀ, contiguous, so that the loops vectorise), Gram
matrices, and the n × n solves (Gauss–Jordan inverse, Cholesky): at ``n ≈ 10`` LAPACK's call
overhead would dominate. Used by :mod:`secest.decoders._numba_simplex` and
:mod:`secest.decoders._fast_numba`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (before any cached kernel: one joint stamp)
from ._lad_numpy import CHOL_RTOL, LU_RTOL

_TINY = np.finfo(np.float64).tiny

_FM = {"reassoc", "contract", "nsz", "arcp"}  # reassociation lets LLVM vectorise the dot products
_FMA = {"contract"}  # fused multiply-adds only: the order of the sums stays as written


@njit(cache=True)
def _absmax(v):
    """max |v_i| without a temporary (``np.abs(v).max()`` allocates); NaN if any entry is."""
    s = 0.0
    for i in range(v.shape[0]):
        a = abs(v[i])
        if a != a:
            return a
        s = max(s, a)
    return s


@njit(cache=True)
def _within(v, limit):
    """Every |v_i| ≤ limit (False for a NaN entry), without a temporary."""
    for i in range(v.shape[0]):
        if not abs(v[i]) <= limit:
            return False
    return True


@njit(cache=True, fastmath=_FMA)
def _res_t(PhiT, r, x, out):
    """out = r − Φx, from Φᵀ (n, m): loops over the rows the compiler vectorises, five columns
    of Φ per pass (fewer loads and stores of ``out``)."""
    n, m = PhiT.shape
    for i in range(m):
        out[i] = r[i]
    a = 0
    while a + 5 <= n:
        x0, x1, x2, x3, x4 = x[a], x[a + 1], x[a + 2], x[a + 3], x[a + 4]
        for i in range(m):
            out[i] -= (PhiT[a, i] * x0 + PhiT[a + 1, i] * x1 + PhiT[a + 2, i] * x2
                       + PhiT[a + 3, i] * x3 + PhiT[a + 4, i] * x4)
        a += 5
    while a < n:
        xa = x[a]
        for i in range(m):
            out[i] -= PhiT[a, i] * xa
        a += 1


@njit(cache=True, fastmath=_FMA)
def _mul_t(PhiT, d, out):
    """out = Φd, from Φᵀ (as :func:`_res_t`)."""
    n, m = PhiT.shape
    for i in range(m):
        out[i] = 0.0
    a = 0
    while a + 5 <= n:
        d0, d1, d2, d3, d4 = d[a], d[a + 1], d[a + 2], d[a + 3], d[a + 4]
        for i in range(m):
            out[i] += (PhiT[a, i] * d0 + PhiT[a + 1, i] * d1 + PhiT[a + 2, i] * d2
                       + PhiT[a + 3, i] * d3 + PhiT[a + 4, i] * d4)
        a += 5
    while a < n:
        da = d[a]
        for i in range(m):
            out[i] += PhiT[a, i] * da
        a += 1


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
def _gram(FT, G):
    """G = F Fᵀ for F (n, k) (``FT``: the selected rows of Φ, transposed), full symmetric;
    two rows a, a+1 against each row b in one pass (three loads for two products)."""
    n, k = FT.shape
    for a in range(0, n - 1, 2):
        for b in range(a, n):
            s0 = 0.0
            s1 = 0.0
            for i in range(k):
                fb = FT[b, i]
                s0 += FT[a, i] * fb
                s1 += FT[a + 1, i] * fb
            G[a, b] = s0
            G[b, a] = s0
            if b > a:
                G[a + 1, b] = s1
                G[b, a + 1] = s1
    if n % 2 == 1:
        a = n - 1
        s = 0.0
        for i in range(k):
            s += FT[a, i] * FT[a, i]
        G[a, a] = s


@njit(cache=True, fastmath=_FM)
def _atv2(PhiT, v, w, out_v, out_w):
    """out_v = Φᵀv and out_w = Φᵀw in one pass over Φ."""
    n, m = PhiT.shape
    for a in range(n):
        s = 0.0
        t = 0.0
        for i in range(m):
            p = PhiT[a, i]
            s += p * v[i]
            t += p * w[i]
        out_v[a] = s
        out_w[a] = t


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
    """out = M⁻¹ by Gauss–Jordan with partial pivoting (M is left intact). False if singular.

    In place on ``work``: each step's pivot column becomes a column of the inverse (the
    classical layout), so a row update is one pass of n instead of two (the eliminated
    columns of M and the inverse's columns not yet begun are zeros and unit vectors that
    the two-array form updated as well); the pivot search and the row swap select instead of
    branch. The same operations on every entry the two-array form computes: its inverse to
    the bit (a zero's sign aside, where M has zeros). ``out[n−1]`` holds the row permutation
    until the inverse is written."""
    n = M.shape[0]
    big = 0.0
    for a in range(n):
        for b in range(n):
            work[a, b] = M[a, b]
            big = max(big, abs(M[a, b]))
    perm = out[n - 1]  # the inverse's column that each row of work began as (as floats)
    for a in range(n):
        perm[a] = a
    for c in range(n):
        piv = c
        pv = abs(work[c, c])
        for a in range(c + 1, n):
            v = abs(work[a, c])
            better = v > pv
            piv = a if better else piv
            pv = v if better else pv
        if pv <= LU_RTOL * big:
            return False
        for b in range(n):  # (a swap of row c with itself when piv = c)
            t = work[c, b]
            work[c, b] = work[piv, b]
            work[piv, b] = t
        t = perm[c]
        perm[c] = perm[piv]
        perm[piv] = t
        inv = 1.0 / work[c, c]
        work[c, c] = 1.0
        for b in range(n):
            work[c, b] *= inv
        for a in range(n):
            if a != c:
                f = work[a, c]
                work[a, c] = 0.0
                if f != 0.0:
                    for b in range(n):
                        work[a, b] -= f * work[c, b]
    # work's column c is the inverse's column perm[c]; the last row goes through work's first
    for a in range(n - 1):
        for c in range(n):
            out[a, int(perm[c])] = work[a, c]
    for c in range(n):
        work[0, int(perm[c])] = work[n - 1, c]
    for b in range(n):
        out[n - 1, b] = work[0, b]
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
        if s <= CHOL_RTOL * tr:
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
