"""The fast exact LAD path in numpy: the reference algorithm the compiled kernels copy.

``min_x ‖r − Φ x‖₁`` by a predicted basis, a dual witness on the predicted exact fit, and a
perturbed bounded dual simplex, certified at the end (see :mod:`secest.decoders.fast` for the
method). :mod:`secest.decoders._fast_numba` holds the same functions as loops numba compiles
(same steps, same choices, same tolerances; ``tests/test_decoders_fast.py`` checks the two agree
window by window). Nothing here is trusted: every answer is certified before it is returned.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgWarning, lu_factor, lu_solve

from .base import next_rows
from .certificate import CERT_RTOL, certificate_figures

__all__ = [
    "ZERO_RTOL", "BOUND_TOL", "DEFAULT_MAX_PIVOTS", "DEFAULT_IRLS_ITERS", "NEWTON_ITERS",
    "PERTURB_RTOL", "REFACTOR_EVERY", "FARKAS_RTOL", "IRLS_FLOOR_RTOL", "FastSolution", "irls",
    "pick_basis", "witness", "dual_simplex", "next_rows", "solve_window", "perturbation",
    "inverse_row_norms", "fit_score", "farkas_score",
]

#: A residual ``|r_i − φ_iᵀx| ≤ ZERO_RTOL · ‖r‖∞`` counts as zero (the row is fitted exactly).
ZERO_RTOL = 1e-9
#: The dual simplex accepts ``|w_B| ≤ 1 + BOUND_TOL`` as feasible (the certificate re-checks).
BOUND_TOL = 1e-10
#: Pivot limit of the dual simplex per window before falling back to HiGHS.
DEFAULT_MAX_PIVOTS = 100
#: IRLS steps used to predict the zero-residual rows of a window with no previous solution.
DEFAULT_IRLS_ITERS = 4
#: Semismooth Newton steps of the witness search on a degenerate vertex. More steps certify more
#: exact fits by prediction but cost the windows that have no witness: damped, the witnesses of
#: the bench's T = 46 windows need 9–17 steps; 12 gave the lowest median of 8, 12 and 20
#: (``python -m bench.bench_streaming``, alternating runs).
NEWTON_ITERS = 12
#: IRLS weights are ``1 / max(|residual|, IRLS_FLOOR_RTOL · ‖r‖∞)``.
IRLS_FLOOR_RTOL = 1e-12
#: Relative size of the cost perturbation in the dual simplex.
PERTURB_RTOL = 1e-7
#: The explicit basis inverse of the dual simplex is refactored every this many pivots.
REFACTOR_EVERY = 16
#: Cholesky declines a pivot below this times the largest diagonal entry (not positive definite).
CHOL_RTOL = 1e-13
#: Gauss–Jordan (the basis inverse) declines a pivot below this times the largest entry.
LU_RTOL = 1e-14
#: Greedy basis choice: a row joins when its part orthogonal to the rows chosen is at least this
#: fraction of its norm.
INDEPENDENCE_RTOL = 1e-4
#: The witness's equality ``Φ_Zᵀ w_Z = h`` must hold to this times the column scale.
WITNESS_RTOL = 1e-10
#: The witness search stops when a Newton iterate ``λ`` proves that no witness exists (Farkas:
#: ``hᵀλ > ‖Φ_Z λ‖₁`` means ``Φ_Zᵀ w_Z = h`` has no solution with ``|w_Z| ≤ 1``), with this
#: relative margin over the rounding of the two sides.
FARKAS_RTOL = 1e-9
#: The witness search's Newton steps are damped (Armijo on its dual function, sufficient
#: decrease ``ARMIJO``) by halving at most ``DAMPING_HALVINGS`` times.
ARMIJO = 1e-4
DAMPING_HALVINGS = 20
_TINY = np.finfo(float).tiny
_PERTURB_CACHE: dict[int, np.ndarray] = {}

# return codes (the same as the compiled window kernel's)
FAILED, PREDICTED, SIMPLEX = 0, 1, 2


def perturbation(rows: int) -> np.ndarray:
    """A fixed pseudo-random vector in ±[0.5, 1] (the same for every call of the same length)."""
    v = _PERTURB_CACHE.get(rows)
    if v is None:
        g = np.random.default_rng(20160101)
        v = g.uniform(0.5, 1.0, rows) * g.choice([-1.0, 1.0], rows)
        v.setflags(write=False)
        _PERTURB_CACHE[rows] = v
    return v


@dataclass(frozen=True, slots=True)
class FastSolution:
    """One window's certified answer (internal): also the dual witness and the search's figures."""

    x0: np.ndarray
    attack: np.ndarray
    w: np.ndarray
    basis: np.ndarray | None
    code: int
    pivots: int
    #: rows fitted exactly (to ``ZERO_RTOL``)
    zeros: int
    #: the certificate's figures: reconstruction, dual infeasibility, bound violation, gap
    figures: np.ndarray

    @property
    def gap(self) -> float:
        return float(self.figures[3])


def _cholesky(G: np.ndarray) -> np.ndarray | None:
    """Lower Cholesky factor, None when a pivot falls below ``CHOL_RTOL`` of the diagonal."""
    try:
        L = np.linalg.cholesky(G)
    except np.linalg.LinAlgError:
        return None
    d = np.diag(L)
    if d.min(initial=np.inf) ** 2 <= CHOL_RTOL * max(float(np.diag(G).max(initial=0.0)), 0.0):
        return None
    return L


def _chol_solve(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.solve(L.T, np.linalg.solve(L, b))


def _basis_inverse(Phi: np.ndarray, basis: np.ndarray) -> np.ndarray | None:
    """``Φ_B⁻¹`` (the explicit inverse the dual simplex updates in product form) by LU with
    partial pivoting; None when a pivot is below ``LU_RTOL · max|Φ_B|`` (the compiled
    Gauss–Jordan's test)."""
    PB = Phi[basis]
    with warnings.catch_warnings():  # an exactly singular Φ_B is reported below, not warned
        warnings.simplefilter("ignore", LinAlgWarning)
        lu, piv = lu_factor(PB, check_finite=False)
    if np.abs(np.diag(lu)).min(initial=np.inf) <= LU_RTOL * np.abs(PB).max(initial=0.0):
        return None
    return lu_solve((lu, piv), np.eye(PB.shape[0]), check_finite=False)


def irls(Phi: np.ndarray, r: np.ndarray, iters: int) -> np.ndarray | None:
    """A cold-start guess of the LAD ``x``: least squares, then ``iters`` reweighted steps
    ``x = (Φᵀ D Φ)⁻¹ Φᵀ D r`` with ``D = diag(1 / max(|r − Φx|, IRLS_FLOOR_RTOL ‖r‖∞))``
    (Cholesky). None when a normal matrix is not positive definite."""
    scale = max(float(np.abs(r).max(initial=0.0)), _TINY)
    wts = np.ones(r.size)
    x = None
    for it in range(iters + 1):
        L = _cholesky(Phi.T @ (Phi * wts[:, None]))  # Φᵀ D Φ
        if L is None:
            return None
        x = _chol_solve(L, Phi.T @ (wts * r))
        if it == iters:
            break
        wts = 1.0 / np.maximum(np.abs(r - Phi @ x), IRLS_FLOOR_RTOL * scale)
    return x


def pick_basis(Phi: np.ndarray, score: np.ndarray,
               pref: np.ndarray | None = None) -> np.ndarray | None:
    """``n`` independent rows, greedily: the candidate rows ``pref`` first (by increasing
    ``score``, ties by index), then every row by increasing ``score`` (ties by index); a row
    joins when Gram–Schmidt (two rounds) leaves at least ``INDEPENDENCE_RTOL`` of its norm.
    None when no ``n`` independent rows are found."""
    m, n = Phi.shape
    Q = np.zeros((0, n))
    basis: list[int] = []
    best = np.argsort(score, kind="stable")
    orders = [best[: min(m, 3 * n)], best]
    if pref is not None and len(pref):
        cand = np.unique(np.asarray(pref, dtype=np.int64))  # sorted: ties by index
        cand = cand[(cand >= 0) & (cand < m)]
        orders.insert(0, cand[np.argsort(score[cand], kind="stable")])
    for order in orders:
        for i in order:
            if i in basis:
                continue
            v = Phi[i].copy()
            norm0 = float(np.sqrt(v @ v))
            if norm0 == 0.0:
                continue
            v -= Q.T @ (Q @ v)
            v -= Q.T @ (Q @ v)
            nv = float(np.sqrt(v @ v))
            if nv <= INDEPENDENCE_RTOL * norm0:
                continue
            Q = np.vstack([Q, v / nv])
            basis.append(int(i))
            if len(basis) == n:
                return np.array(basis, dtype=np.int64)
    return None


def inverse_row_norms(Phi: np.ndarray) -> np.ndarray:
    """``1 / ‖φ_i‖`` of each row of Φ (0 for a zero row, which no basis takes)."""
    norms = np.sqrt((Phi * Phi).sum(axis=1))
    out = np.zeros_like(norms)
    np.divide(1.0, norms, out=out, where=norms > 0.0)
    return out


def fit_score(res: np.ndarray, rinv: np.ndarray) -> np.ndarray:
    """The start pick's score of each row for a point with residuals ``res``: its distance
    ``|res_i| / ‖φ_i‖`` from the row's hyperplane ``φ_iᵀx = r_i`` (``rinv``:
    :func:`inverse_row_norms`). The plain ``|res_i|`` ranked first the small rows (late steps
    of a decaying Φ), most of them dependent on the rows already taken, each a wasted try
    (``docs/performance.md``)."""
    return np.abs(res) * rinv


def farkas_score(Phi: np.ndarray, farkas, rinv: np.ndarray) -> np.ndarray:
    """The start pick's score after a failed witness whose iterate ``λ`` proved the exact fit
    on ``Z`` not optimal (``farkas = (λ, Z)``): a zero row scores ``|φ_iᵀλ| / ‖φ_i‖``, the rate
    at which a step along λ (the direction of the proof) moves it off its hyperplane, every
    other row ``inf``. The rows a step towards the optimum keeps fitted come first; among the
    exact fit's zero rows the residuals are rounding, which say nothing."""
    lam, Z = farkas
    return np.where(Z, np.abs(Phi @ lam) * rinv, np.inf)


def witness(Phi: np.ndarray, r: np.ndarray, x: np.ndarray, res: np.ndarray, ztol: float,
            newton_iters: int, col_scale: float):
    """Refit ``x`` on its zero rows ``Z`` and look for ``w_Z`` in the box with
    ``Φ_Zᵀ w_Z = h = −Φ_Nᵀ sign(res_N)``: the projection of 0 onto that set, by semismooth
    Newton on its dual (``w_Z = clip(Φ_Z λ)``; the first step is the minimum-norm dual). The
    search stops early when an iterate ``λ`` is a Farkas certificate that no witness exists
    (``hᵀλ > ‖Φ_Z λ‖₁``, beyond ``FARKAS_RTOL``): on a window whose l1 optimum is not the
    predicted fit the Newton steps could not succeed, and they were most of its cost. Each
    Newton step is damped (:func:`_damped_step`): undamped, the iterates can cycle and miss a
    witness that exists (a simplex pass to the same exact fit then pays for it).

    Returns ``(x, res, w, zero_rows, farkas)``; ``w`` is None when no witness was found,
    ``farkas`` the pair ``(λ, Z)`` when an iterate proved that none exists (else None).
    """
    m, n = Phi.shape
    Z = np.abs(res) <= ztol
    nz = int(Z.sum())
    if nz <= n:
        return x, res, None, nz, None
    s = np.where(res > 0, 1.0, -1.0)
    PZ = Phi[Z]
    G = PZ.T @ PZ
    L = _cholesky(G)
    if L is None:
        return x, res, None, nz, None
    h = -(Phi[~Z].T @ s[~Z])
    x = x + _chol_solve(L, PZ.T @ res[Z])  # refit on Z
    res = r - Phi @ x
    lam = _chol_solve(L, h)
    tol = WITNESS_RTOL * col_scale
    for it in range(newton_iters + 1):
        v = PZ @ lam
        hl = float(h @ lam)
        l1 = float(np.abs(v).sum())
        if hl > l1 + FARKAS_RTOL * (l1 + float(np.abs(h * lam).sum())):
            # for every |w_Z| ≤ 1: (Φ_Zᵀw_Z)ᵀλ ≤ ‖Φ_Z λ‖₁ < hᵀλ, so no witness
            return x, res, None, nz, (lam, Z)
        wz = np.clip(v, -1.0, 1.0)
        free = np.abs(v) < 1.0
        g = PZ.T @ wz - h
        if np.abs(g).max() <= tol:
            w = s.copy()
            w[Z] = wz
            return x, res, w, nz, None
        if it == newton_iters or free.sum() < n:
            break
        PF = PZ[free]
        L = _cholesky(PF.T @ PF)  # Newton on the free rows: (Φ_FᵀΦ_F) δ = g, λ ← λ − tδ
        if L is None:
            break
        delta = _chol_solve(L, g)
        t = _damped_step(v, PZ @ delta, float(h @ delta), float(g @ delta))
        if t == 0.0:
            break
        lam = lam - t * delta
    return x, res, None, nz, None


def _huber_sum(v: np.ndarray) -> float:
    """``Σ ρ(v_i)`` with ``ρ(s) = s²/2`` for ``|s| ≤ 1``, ``|s| − 1/2`` beyond."""
    a = np.abs(v)
    return float(np.where(a <= 1.0, 0.5 * a * a, a - 0.5).sum())


def _damped_step(v: np.ndarray, u: np.ndarray, hd: float, slope: float) -> float:
    """The step ``t`` along the Newton direction ``−δ`` of the witness search: the first of
    1, ½, … , ``2**−DAMPING_HALVINGS`` with Armijo's decrease of the dual function
    ``ψ(λ) = Σ_Z ρ(φ_iᵀλ) − hᵀλ`` (whose gradient is ``Φ_Zᵀ clip(Φ_Z λ) − h``): ``v = Φ_Z λ``,
    ``u = Φ_Z δ``, ``hd = hᵀδ``, ``slope = ∇ψᵀδ``. 0 when none decreases ψ (no step is
    taken). The full step is the undamped search's; damping is what keeps a step that
    overshoots (the iterates of the undamped search can cycle and miss a witness that exists)
    from undoing the progress.
    """
    psi0 = _huber_sum(v)
    t = 1.0
    for _ in range(DAMPING_HALVINGS + 1):
        if _huber_sum(v - t * u) + t * hd <= psi0 - ARMIJO * t * slope:
            return t
        t *= 0.5
    return 0.0


def dual_simplex(Phi: np.ndarray, r0: np.ndarray, perturb: np.ndarray, basis: np.ndarray,
                 max_pivots: int):
    """Bounded dual simplex with the bound-flipping ratio test on ``max rᵀw, Φᵀw = 0,
    |w| ≤ 1``, costs perturbed by ``‖r‖∞ · perturb``, priced by exact dual steepest edge.

    Returns ``(ok, pivots, basis, w)``; ``w`` is the final vertex (nonbasic at ±1).
    """
    m, n = Phi.shape
    scale = max(float(np.abs(r0).max(initial=0.0)), _TINY)
    r = r0 + scale * perturb
    B = np.array(basis, dtype=np.int64)
    Binv = _basis_inverse(Phi, B)
    if Binv is None:
        return False, 0, B, None
    x = Binv @ r[B]
    res = r - Phi @ x
    u = np.where(res >= 0.0, 1.0, -1.0)  # nonbasic bounds: dual feasible (res·u ≥ 0)
    u[B] = 0.0
    res[B] = 0.0
    for pivot in range(max_pivots + 1):
        wB = -(Binv.T @ (Phi.T @ u))  # Φ_Bᵀ w_B = −Φ_Nᵀ u_N
        viol = np.abs(wB) - 1.0
        price = np.where(viol > BOUND_TOL, viol * viol / (Binv * Binv).sum(axis=0), 0.0)
        lv = int(np.argmax(price))
        if price[lv] <= 0.0:
            w = u.copy()
            w[B] = wB
            return True, pivot, B, w
        if pivot == max_pivots:
            break
        slack = viol[lv]
        sigma = 1.0 if wB[lv] > 0 else -1.0
        d = -sigma * Binv[:, lv]  # x moves along d: row l's residual becomes σ-signed
        alpha = Phi @ d
        alpha[B] = 0.0
        cand = np.flatnonzero(u * alpha > 0.0)  # residuals moving towards (and through) zero
        if cand.size == 0 or 2.0 * np.abs(alpha[cand]).sum() < slack:
            return False, pivot, B, None
        t = np.maximum(res[cand] / alpha[cand], 0.0)
        order = np.argsort(t, kind="stable")
        cum = np.cumsum(2.0 * np.abs(alpha[cand[order]]))
        k = int(np.searchsorted(cum, slack, side="left"))
        if k >= cand.size:
            return False, pivot, B, None
        q = int(cand[order[k]])
        tq = float(t[order[k]])
        passed = cand[order[:k]]
        u[passed] = -u[passed]  # bound flips of the long step
        x = x + tq * d
        res = res - tq * alpha
        leaving = B[lv]
        res[leaving] = -tq * float(Phi[leaving] @ d)
        u[leaving] = sigma
        u[q] = 0.0
        res[q] = 0.0
        B[lv] = q
        if (pivot + 1) % REFACTOR_EVERY == 0:
            Binv = _basis_inverse(Phi, B)
            if Binv is None:
                return False, pivot + 1, B, None
            x = Binv @ r[B]
            res = r - Phi @ x
            res[B] = 0.0
        else:
            z = Phi[q] @ Binv  # replace row l of Φ_B by φ_q: Binv ← Binv − c (z − e_l)/z_l
            zl = z[lv]
            if abs(zl) <= LU_RTOL * max(float(np.abs(z).max()), _TINY):
                return False, pivot + 1, B, None
            z[lv] -= 1.0
            Binv = Binv - np.outer(Binv[:, lv] / zl, z)
    return False, max_pivots, B, None


def _fit_basis(Phi: np.ndarray, r: np.ndarray, basis: np.ndarray) -> np.ndarray | None:
    Binv = _basis_inverse(Phi, basis)
    return None if Binv is None else Binv @ r[basis]


def _certified(Phi, r, x, w, col_scale, rtol):
    """(attack, figures, ok) of certify_l1 for ``x`` with the attack ``r − Φx``."""
    attack = r - Phi @ x
    figs = certificate_figures(Phi, r[None], x[None], attack[None], w[None])[:, 0]
    return attack, figs, bool((figs[1:] <= rtol).all())


def solve_window(Phi, r, perturb, col_scale, *, x_guess=None, x_alt=None, pref=None,
                 max_pivots=DEFAULT_MAX_PIVOTS, irls_iters=DEFAULT_IRLS_ITERS,
                 newton_iters=NEWTON_ITERS, rtol=CERT_RTOL) -> FastSolution | None:
    """One window, certified: the prediction's witness, else the dual simplex, then a clean-up
    without perturbation. None if nothing certified (the caller falls back to HiGHS).

    ``x_guess`` predicts an exact fit (default: IRLS); a guess fitting at most ``n`` rows is
    snapped to the vertex of the ``n`` independent rows nearest it (:func:`fit_score`: the
    distance ``|res_i| / ‖φ_i‖`` from each row's hyperplane), or nearest ``x_alt`` when that is
    given (the start the simplex takes then: one pick serves both). Where the witness fails, the
    simplex starts from the basis :func:`pick_basis` takes by, in this order: the distance
    from ``x_alt`` when given; else, when the failed witness's iterate ``λ`` proved the exact
    fit not optimal, the rate at which a step along ``λ`` moves each of the fit's zero rows
    (:func:`farkas_score`); else the snapped vertex, or the distance from the guess. Every
    start basis takes the candidate rows ``pref`` first (the previous optimal basis one step
    on, :func:`next_rows`).
    """
    m, n = Phi.shape
    scale = max(float(np.abs(r).max(initial=0.0)), _TINY)
    ztol = ZERO_RTOL * scale
    rinv = inverse_row_norms(Phi)
    x = irls(Phi, r, irls_iters) if x_guess is None else np.array(x_guess, dtype=float)
    if x is None:
        return None
    res = r - Phi @ x
    basis = None
    # the simplex's start when x_alt is given: picked once, here when the guess must be snapped
    alt_score = None if x_alt is None else fit_score(r - Phi @ x_alt, rinv)
    if int((np.abs(res) <= ztol).sum()) <= n:  # not an exact fit: snap to a vertex
        basis = pick_basis(Phi, fit_score(res, rinv) if alt_score is None else alt_score, pref)
        if basis is None:
            return None
        x = _fit_basis(Phi, r, basis)
        if x is None:
            return None
        res = r - Phi @ x
    x, res, w, nz, farkas = witness(Phi, r, x, res, ztol, newton_iters, col_scale)
    if w is not None:
        attack, figs, ok = _certified(Phi, r, x, w, col_scale, rtol)
        if ok:
            return FastSolution(x, attack, w, None, PREDICTED, 0, nz, figs)
    if alt_score is not None:
        if basis is None:  # (else the snap took the rows nearest x_alt: the same pick)
            basis = pick_basis(Phi, alt_score, pref)
    elif farkas is not None:
        basis = pick_basis(Phi, farkas_score(Phi, farkas, rinv), pref)
    elif basis is None:
        basis = pick_basis(Phi, fit_score(res, rinv), pref)
    if basis is None:
        return None
    pivots = 0
    for pert in (perturb, np.zeros(m)):  # then the clean-up without perturbation, as HiGHS does
        ok, piv, basis, w = dual_simplex(Phi, r, pert, basis, max_pivots)
        pivots += piv
        if not ok:
            return None
        x = _fit_basis(Phi, r, basis)
        if x is None:
            return None
        res = r - Phi @ x
        nz = int((np.abs(res) <= ztol).sum())
        attack, figs, ok = _certified(Phi, r, x, w, col_scale, rtol)
        if ok:
            return FastSolution(x, attack, w, basis, SIMPLEX, pivots, nz, figs)
        if nz > n:  # a degenerate final vertex whose basis dual rounding spoilt: the Z witness
            x2, _, w2, nz, _ = witness(Phi, r, x, res, ztol, newton_iters, col_scale)
            if w2 is not None:
                attack, figs, ok = _certified(Phi, r, x2, w2, col_scale, rtol)
                if ok:
                    return FastSolution(x2, attack, w2, basis, SIMPLEX, pivots, nz, figs)
    return None


def solve_consecutive(Phi, R, perturb, col_scale, A_shift, block=0,
                      **kw) -> list[FastSolution | None]:
    """:func:`solve_window` over the rows of ``R`` in order, each guessed from its predecessor:
    the last exact fit propagated by ``A_shift`` (``Φ[p:] = Φ[:−p] A``, ``p = block``) when that
    fits more than ``n`` rows exactly (else IRLS), and a generic vertex's ``x`` propagated as
    ``x_alt``, its basis one step on (:func:`next_rows`) as the start's candidates.
    ``A_shift`` None: every window cold. (The compiled ``_batch_range`` is this loop.)"""
    m, n = Phi.shape
    out: list[FastSolution | None] = []
    x_track = x_gen = pref = None
    for r in R:
        guess = alt = None
        if A_shift is not None and x_track is not None:
            x_track = A_shift @ x_track
            ztol = ZERO_RTOL * max(float(np.abs(r).max(initial=0.0)), _TINY)
            if int((np.abs(r - Phi @ x_track) <= ztol).sum()) > n:
                guess = x_track
        if A_shift is not None and x_gen is not None:
            alt = A_shift @ x_gen
        sol = solve_window(Phi, r, perturb, col_scale, x_guess=guess, x_alt=alt,
                           pref=pref if alt is not None else None, **kw)
        out.append(sol)
        x_gen = pref = None
        if sol is not None:
            if sol.zeros > n:
                x_track = sol.x0
            else:
                x_gen = sol.x0
                if sol.basis is not None and block > 0:
                    pref = next_rows(sol.basis, block)
    return out
