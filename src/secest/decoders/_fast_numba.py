"""Compiled kernels of the fast path (optional: used only when numba is installed).

The same algorithm as the numpy functions in :mod:`secest.decoders.fast` — predicted basis, the
minimum-norm dual on the zero-residual rows, a perturbed bounded dual simplex — as loops that
numba compiles, because at ``n = 10`` a pivot is a few thousand flops and numpy's per-call
overhead (about 1 µs a call, 20 calls a pivot) would otherwise be all the time there is. The
certificate's figures are computed here with the same formulas as ``certify_l1`` (tested equal).
Nothing in here is trusted: every answer is certified before it is returned.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_TINY = np.finfo(np.float64).tiny

# return codes of lad_kernel
FAILED, PREDICTED, SIMPLEX = 0, 1, 2


@njit(cache=True)
def _residual(Phi, r, x, out):
    m, n = Phi.shape
    for i in range(m):
        s = r[i]
        for j in range(n):
            s -= Phi[i, j] * x[j]
        out[i] = s


@njit(cache=True)
def _gram(PT, weights, G):
    """G = Φᵀ diag(weights) Φ, from PT (n², m): the row outer products φ_iφ_iᵀ flattened."""
    n = G.shape[0]
    G[:, :] = (PT @ weights).reshape(n, n)


@njit(cache=True)
def irls_kernel(Phi, PT, r, iters, x):
    m, n = Phi.shape
    scale = max(np.abs(r).max(), _TINY)
    G = np.empty((n, n))
    wts = np.ones(m)
    res = np.empty(m)
    for it in range(iters + 1):
        _gram(PT, wts, G)
        rhs = (wts * r) @ Phi
        x[:] = np.linalg.solve(G, rhs)
        if it == iters:
            break
        _residual(Phi, r, x, res)
        for i in range(m):
            wts[i] = 1.0 / max(abs(res[i]), 1e-12 * scale)


@njit(cache=True)
def _pick_basis(Phi, score, pref, basis):
    """Greedy: preferred rows, then rows by increasing score, kept if independent enough."""
    m, n = Phi.shape
    Q = np.zeros((n, n))
    k = 0
    kc = min(m, 3 * n)
    # the kc best-scored rows, sorted (insertion into a short sorted buffer: no full sort)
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
    v = np.empty(n)
    for pass_ in range(3):
        if pass_ == 2:  # the best-scored rows were dependent: try every row
            order = np.argsort(score)
        cnt = pref.size if pass_ == 0 else order.size
        for c in range(cnt):
            i = pref[c] if pass_ == 0 else order[c]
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
def _predict_certify(Phi, PT, r, x, ztol, w, clamp_rounds):
    """Refit x on its zero rows Z, min-norm dual there (+ box active set). True if w found."""
    m, n = Phi.shape
    res = np.empty(m)
    _residual(Phi, r, x, res)
    Z = np.abs(res) <= ztol
    nz = Z.sum()
    if nz <= n:  # a non-degenerate vertex: the simplex's basis dual is the one witness
        return False, nz
    G = np.empty((n, n))
    _gram(PT, Z.astype(np.float64), G)
    rhs = np.zeros((n, 2))
    for i in range(m):
        if Z[i]:
            for a in range(n):
                rhs[a, 0] += Phi[i, a] * res[i]
        else:
            s = 1.0 if res[i] > 0 else -1.0
            for a in range(n):
                rhs[a, 1] -= Phi[i, a] * s  # h = −Φ_Nᵀ sign(res_N)
    h = rhs[:, 1].copy()
    y = np.linalg.solve(G, rhs)
    for a in range(n):
        x[a] += y[a, 0]
    _residual(Phi, r, x, res)
    worst = 0.0
    for i in range(m):
        if Z[i]:
            s = 0.0
            for a in range(n):
                s += Phi[i, a] * y[a, 1]
            w[i] = s
            worst = max(worst, abs(s))
        else:
            w[i] = 1.0 if res[i] > 0 else -1.0
    if worst <= 1.0:
        return True, nz
    free = Z.copy()
    for _ in range(clamp_rounds):
        nfree = 0
        for i in range(m):
            if free[i] and abs(w[i]) > 1.0:
                w[i] = 1.0 if w[i] > 0 else -1.0
                free[i] = False
            if free[i]:
                nfree += 1
        if nfree < n:
            return False, nz
        # re-solve the free rows: Φ_Fᵀ w_F = h − Φ_Cᵀ w_C (C = clamped rows of Z)
        rhs1 = h.copy()
        for i in range(m):
            if Z[i] and not free[i]:
                for a in range(n):
                    rhs1[a] -= Phi[i, a] * w[i]
        _gram(PT, free.astype(np.float64), G)
        y1 = np.linalg.solve(G, rhs1)
        worst = 0.0
        for i in range(m):
            if free[i]:
                s = 0.0
                for a in range(n):
                    s += Phi[i, a] * y1[a]
                w[i] = s
                worst = max(worst, abs(s))
        if worst <= 1.0:
            return True, nz
    return False, nz


@njit(cache=True)
def _dual_simplex(Phi, r0, perturb, basis, max_pivots, bound_tol, w):
    """Perturbed bounded dual simplex with a bound-flipping ratio test; fills w, updates basis."""
    m, n = Phi.shape
    scale = max(np.abs(r0).max(), _TINY)
    r = r0 + scale * perturb
    PB = np.empty((n, n))
    for a in range(n):
        PB[a] = Phi[basis[a]]
    Binv = np.linalg.solve(PB, np.eye(n))
    rB = np.empty(n)
    for a in range(n):
        rB[a] = r[basis[a]]
    x = Binv @ rB
    res = np.empty(m)
    _residual(Phi, r, x, res)
    u = np.empty(m)
    for i in range(m):
        u[i] = 1.0 if res[i] >= 0.0 else -1.0
    for a in range(n):
        u[basis[a]] = 0.0
        res[basis[a]] = 0.0
    g = np.zeros(n)  # g = Φᵀu
    for i in range(m):
        if u[i] != 0.0:
            for a in range(n):
                g[a] += Phi[i, a] * u[i]
    wB = np.empty(n)
    z = np.empty(n)
    d = np.empty(n)
    alpha = np.empty(m)
    cand = np.empty(m, dtype=np.int64)
    tc = np.empty(m)
    for pivot in range(max_pivots + 1):
        # w_B = −Binvᵀ g
        lmax = -1
        vmax = bound_tol
        for a in range(n):
            s = 0.0
            for b in range(n):
                s -= Binv[b, a] * g[b]
            wB[a] = s
            if abs(s) - 1.0 > vmax:
                vmax = abs(s) - 1.0
                lmax = a
        if lmax < 0:
            for i in range(m):
                w[i] = u[i]
            for a in range(n):
                w[basis[a]] = wB[a]
            return True, pivot
        if pivot == max_pivots:
            return False, pivot
        l = lmax
        sigma = 1.0 if wB[l] > 0 else -1.0
        for a in range(n):
            d[a] = -sigma * Binv[a, l]
        # α = Φ d (a dense loop the compiler vectorises), then the breakpoints
        for i in range(m):
            s = 0.0
            for a in range(n):
                s += Phi[i, a] * d[a]
            alpha[i] = s
        nc = 0
        for i in range(m):
            if u[i] * alpha[i] > 0.0:  # u = 0 on the basis rows
                cand[nc] = i
                tc[nc] = max(res[i] / alpha[i], 0.0)
                nc += 1
        for a in range(n):
            alpha[basis[a]] = 0.0
        if nc == 0:
            return False, pivot
        # long step: pass breakpoints in increasing t while they do not remove the violation
        slack = vmax
        cum = 0.0
        q = -1
        tq = 0.0
        done = 0
        while done < nc:
            kmin = -1
            tmin = np.inf
            for c in range(nc):
                if tc[c] < tmin:
                    tmin = tc[c]
                    kmin = c
            j = cand[kmin]
            cum += 2.0 * abs(alpha[j])
            if cum >= slack:
                q = j
                tq = tmin
                break
            # flip j: u_j → −u_j, g += −2 u_j φ_j
            for a in range(n):
                g[a] -= 2.0 * u[j] * Phi[j, a]
            u[j] = -u[j]
            tc[kmin] = np.inf
            done += 1
        if q < 0:
            return False, pivot
        for a in range(n):
            x[a] += tq * d[a]
        for i in range(m):
            res[i] -= tq * alpha[i]
        leaving = basis[l]
        s = 0.0
        for a in range(n):
            s += Phi[leaving, a] * d[a]
        res[leaving] = -tq * s
        # leaving goes to bound σ, entering leaves its bound
        for a in range(n):
            g[a] += sigma * Phi[leaving, a] - u[q] * Phi[q, a]
        u[leaving] = sigma
        u[q] = 0.0
        res[q] = 0.0
        basis[l] = q
        if (pivot + 1) % 16 == 0:
            for a in range(n):
                PB[a] = Phi[basis[a]]
                rB[a] = r[basis[a]]
            Binv = np.linalg.solve(PB, np.eye(n))
            x = Binv @ rB
            _residual(Phi, r, x, res)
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
            zl = z[l]
            if abs(zl) <= 1e-14 * zmax:
                return False, pivot + 1
            z[l] -= 1.0
            for a in range(n):
                ca = Binv[a, l] / zl
                for b in range(n):
                    Binv[a, b] -= ca * z[b]
    return False, max_pivots


@njit(cache=True)
def lad_kernel(Phi, PT, perturb, r, x_guess, use_guess, pref, iopt, fopt, x, w, basis):
    """One window. Returns (code, pivots, zero_rows); fills x, w, basis.

    ``iopt = (max_pivots, irls_iters, clamp_rounds)``, ``fopt = (zero_rtol, bound_tol)``; the
    perturbation is already scaled by its relative size.
    """
    m, n = Phi.shape
    max_pivots, irls_iters, clamp_rounds = iopt[0], iopt[1], iopt[2]
    zero_rtol, bound_tol = fopt[0], fopt[1]
    scale = max(np.abs(r).max(), _TINY)
    ztol = zero_rtol * scale
    if use_guess:
        x[:] = x_guess
    else:
        irls_kernel(Phi, PT, r, irls_iters, x)
    res = np.empty(m)
    _residual(Phi, r, x, res)
    if not _pick_basis(Phi, np.abs(res), pref, basis):
        return FAILED, 0, 0
    PB = np.empty((n, n))
    rB = np.empty(n)
    for a in range(n):
        PB[a] = Phi[basis[a]]
        rB[a] = r[basis[a]]
    x[:] = np.linalg.solve(PB, rB)
    ok, nz = _predict_certify(Phi, PT, r, x, ztol, w, clamp_rounds)
    if ok:
        return PREDICTED, 0, nz
    ok, piv = _dual_simplex(Phi, r, perturb, basis, max_pivots, bound_tol, w)
    if not ok:
        return FAILED, piv, 0
    for a in range(n):
        PB[a] = Phi[basis[a]]
        rB[a] = r[basis[a]]
    x[:] = np.linalg.solve(PB, rB)
    _residual(Phi, r, x, res)
    nz = 0
    for i in range(m):
        if abs(res[i]) <= ztol:
            nz += 1
    return SIMPLEX, piv, nz


@njit(cache=True)
def certify_kernel(Phi, r, x, w, col_scale):
    """certify_l1's figures: (reconstruction, dual infeasibility, bound violation, gap).

    The attack is ``r − Φx`` by construction, so the reconstruction figure is its rounding.
    """
    m, n = Phi.shape
    r_inf = _TINY
    r_one = 0.0
    e_one = 0.0
    rw = 0.0
    recon = 0.0
    bound = 0.0
    dual = np.zeros(n)
    for i in range(m):
        px = 0.0
        for a in range(n):
            px += Phi[i, a] * x[a]
            dual[a] += Phi[i, a] * w[i]
        e = r[i] - px
        recon = max(recon, abs(px + e - r[i]))
        ar = abs(r[i])
        r_inf = max(r_inf, ar)
        r_one += ar
        e_one += abs(e)
        rw += r[i] * w[i]
        bound = max(bound, abs(w[i]) - 1.0)
    r_one = max(r_one, _TINY)
    dual_inf = np.abs(dual).max() / max(col_scale, _TINY)
    return recon / r_inf, dual_inf, bound, abs(e_one - rw) / r_one


@njit(cache=True)
def lad_batch_kernel(Phi, PT, perturb, R, X_guess, use_guess, iopt, fopt, col_scale, X, W, Bases,
                     codes, pivots, zeros, figures):
    """lad_kernel and certify_kernel over the rows of R (one core, one window after another)."""
    N = R.shape[0]
    pref = np.empty(0, dtype=np.int64)
    for k in range(N):
        c, p, z = lad_kernel(Phi, PT, perturb, R[k], X_guess[k], use_guess, pref, iopt, fopt,
                             X[k], W[k], Bases[k])
        codes[k] = c
        pivots[k] = p
        zeros[k] = z
        if c != FAILED:
            f = certify_kernel(Phi, R[k], X[k], W[k], col_scale)
            for j in range(4):
                figures[k, j] = f[j]
