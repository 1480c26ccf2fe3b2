"""The compiled dual simplex of ``secest.decoders._numba_simplex`` with one change, for
``bench.pivot_rules``: the leaving row is the one, among the ``top`` best by dual steepest edge,
whose long step gains the most dual objective (each tried: its direction, ``α = Φd`` and
ratio test). ``top = 1`` is the decoder's rule. Bench only: the decoder does not use it.

The pivot's update after the ratio test repeats ``_dual_simplex_ws``'s lines. Sharing them as
one compiled function cost the decoder's simplex windows 0.7–1.0% inlined and 1.9% as a call
(``python -m bench.profile_simplex --against``, paired), so the copy stays here;
``tests/test_bench.py::test_pivot_rules_gain_kernel_with_one_candidate_is_the_decoders_simplex``
holds it to the decoder's pivots."""

from __future__ import annotations

import numpy as np
from numba import njit

from secest.decoders._lad_numpy import BOUND_TOL, LU_RTOL, REFACTOR_EVERY
from secest.decoders._numba_linalg import _TINY, _absmax, _atv, _mul_t, _res_t
from secest.decoders._numba_simplex import _dual_simplex2, _fit_basis, _long_step

MAX_PIVOTS = 500


def pivot_parts(Phi, record, rounds):
    """µs per pivot of the decoder's ratio test (``_long_step``) and of ``Φd`` (``_mul_t``),
    each called in a compiled loop over the recorded pivots (best of ``rounds``)."""
    import time

    D = np.array([r[0] for r in record])
    AL = np.array([r[1] for r in record])
    U = np.array([r[2] for r in record])
    RS = np.array([r[3] for r in record])
    SL = np.array([r[4] for r in record])
    PhiT = np.ascontiguousarray(Phi.T)
    best = [np.inf, np.inf]
    for _ in range(rounds + 1):  # (the first round compiles)
        t0 = time.perf_counter_ns()
        _ratio_loop(AL, U, RS, SL)
        t1 = time.perf_counter_ns()
        _product_loop(PhiT, D)
        t2 = time.perf_counter_ns()
        best = [min(best[0], t1 - t0), min(best[1], t2 - t1)]
    return best[0] / 1e3 / len(record), best[1] / 1e3 / len(record)


@njit(cache=True)
def _ratio_loop(AL, U, RS, SL):
    m = AL.shape[1]
    ct = np.empty(m)
    cw = np.empty(m)
    P = np.empty(m, np.int64)
    flips = np.empty(m, np.int64)
    s = 0
    for k in range(AL.shape[0]):
        s += _long_step(AL[k], U[k], RS[k], SL[k], ct, cw, P, flips)[0]
    return s


@njit(cache=True)
def _product_loop(PhiT, D):
    out = np.empty(PhiT.shape[1])
    s = 0.0
    for k in range(D.shape[0]):
        _mul_t(PhiT, D[k], out)
        s += out[0]
    return s


def run_kernel(Phi, PhiT, r0, perturb, basis, top):
    """The decoder's compiled simplex from ``basis``: its pivots."""
    return _dual_simplex2(Phi, PhiT, r0, perturb, basis.copy(), MAX_PIVOTS, BOUND_TOL,
                          np.empty(Phi.shape[0]))[1]


def gain_simplex(Phi, PhiT, r0, perturb, basis, top):
    """:func:`_gain` from ``basis``: its pivots (−1 if it failed)."""
    ok, piv = _gain(Phi, PhiT, r0, perturb, basis.copy(), top)
    return piv if ok else -1


@njit(cache=True)
def _gain(Phi, PhiT, r0, perturb, basis, top):
    m, n = Phi.shape
    PB = np.empty((n, n))
    work = np.empty((n, n))
    Binv = np.empty((n, n))
    r = np.empty(m)
    res = np.empty(m)
    u = np.empty(m)
    alpha = np.empty(m)
    alpha2 = np.empty(m)
    tc = np.empty(m)
    cw = np.empty(m)
    x = np.empty(n)
    g = np.empty(n)
    wB = np.empty(n)
    z = np.empty(n)
    d = np.empty(n)
    d2 = np.empty(n)
    pr = np.empty(n)
    cand = np.empty(m, np.int64)
    flips = np.empty(m, np.int64)
    flips2 = np.empty(m, np.int64)
    scale = max(_absmax(r0), _TINY)
    for i in range(m):
        r[i] = r0[i] + scale * perturb[i]
    if not _fit_basis(Phi, r, basis, x, PB, work, Binv):
        return False, 0
    _res_t(PhiT, r, x, res)
    for i in range(m):
        u[i] = 1.0 if res[i] >= 0.0 else -1.0
    for a in range(n):
        u[basis[a]] = 0.0
        res[basis[a]] = 0.0
    _atv(PhiT, u, g)
    for pivot in range(MAX_PIVOTS + 1):
        nv = 0
        for a in range(n):
            s = 0.0
            for b in range(n):
                s -= Binv[b, a] * g[b]
            wB[a] = s
            v = abs(s) - 1.0
            pr[a] = 0.0
            if v > BOUND_TOL:
                nrm = 0.0
                for b in range(n):
                    nrm += Binv[b, a] * Binv[b, a]
                pr[a] = v * v / nrm
                nv += 1
        if nv == 0:
            return True, pivot
        if pivot == MAX_PIVOTS:
            return False, pivot
        best = -1.0
        lv = -1
        q = -1
        tq = 0.0
        F = 0
        sigma = 0.0
        for _ in range(min(top, nv)):
            ab = -1
            pbest = 0.0
            for a in range(n):
                if pr[a] > pbest:
                    pbest = pr[a]
                    ab = a
            if ab < 0:
                break
            pr[ab] = 0.0
            sg = 1.0 if wB[ab] > 0 else -1.0
            slack = abs(wB[ab]) - 1.0
            for a in range(n):
                d2[a] = -sg * Binv[a, ab]
            _mul_t(PhiT, d2, alpha2)
            for a in range(n):
                alpha2[basis[a]] = 0.0
            qq, tt, FF = _long_step(alpha2, u, res, slack, tc, cw, cand, flips2)
            if qq < 0:
                continue
            gain = slack * tt
            for c in range(FF):
                j = flips2[c]
                gain -= cw[j] * (tt - tc[j])
            if gain > best:
                best = gain
                lv = ab
                q = qq
                tq = tt
                F = FF
                sigma = sg
                alpha[:] = alpha2
                d[:] = d2
                flips[:FF] = flips2[:FF]
        if q < 0:
            return False, pivot
        for c in range(F):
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
        if (pivot + 1) % REFACTOR_EVERY == 0:
            if not _fit_basis(Phi, r, basis, x, PB, work, Binv):
                return False, pivot + 1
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
            if abs(zl) <= LU_RTOL * zmax:
                return False, pivot + 1
            z[lv] -= 1.0
            for a in range(n):
                ca = Binv[a, lv] / zl
                for b in range(n):
                    Binv[a, b] -= ca * z[b]
    return False, MAX_PIVOTS
