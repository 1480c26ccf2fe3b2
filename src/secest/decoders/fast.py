"""The fast exact l1 decoder: predicted basis, a bounded dual simplex on the LAD dual, certificate.

``min_x ‖r − Φ x‖₁`` (the paper's program in LAD form) has the dual ``max rᵀw s.t. Φᵀw = 0,
|w| ≤ 1``: ``n`` equality rows and ``pT`` boxed columns. A basis is ``n`` rows ``B`` of Φ; it fixes
``x = Φ_B⁻¹ r_B`` and, with every other ``w_j`` at the bound ``sign(r_j − φ_jᵀx)``, is always dual
feasible, so the *dual simplex* (Barrodale–Roberts' LAD simplex, with the bound-flipping "long
step" ratio test) walks from any basis to the optimum. Each answer then passes the LP optimality
certificate (:func:`secest.decoders.certificate.certify_l1`) or is re-solved by HiGHS.

Three paths produce an answer, reported in ``path``:

``"fast-predict"``
    The zero-residual rows were predicted (from the previous window in a stream, or a few IRLS
    steps on a cold window), ``x0`` is fitted on them, and the dual witness is the minimum-norm
    ``w`` on those rows (a bounded least-squares active set). Under a sparse true attack the
    optimum is highly degenerate (far more than ``n`` rows fit exactly), and this one Gram solve
    proves it optimal where a basis-only dual cannot.
``"fast-simplex"``
    The prediction did not certify; the dual simplex pivoted from the predicted basis.
``"highs-fallback"``
    Neither certified (iteration limit, numerical trouble): HiGHS on the LAD dual (method ``lad``).

Every function here is plain numpy; :meth:`FastLAD.solve_batch` runs the prediction and the
certificate for many windows at once with stacked operations, and the dual simplex in lock-step
over the windows that still need it. With numba (``engine="numba"``, the default when installed)
one compiled kernel per window (:mod:`secest.decoders._fast_numba`) runs prediction, witness,
simplex and certificate; its witness on a degenerate vertex is the projection onto the box by
semismooth Newton (which certifies more exact fits than the clamping active set), it prices by
dual steepest edge, and a batch of consecutive windows guesses each window's ``x0`` from the last
exact fit propagated one step (``Φ[p:] = Φ[:−p] A``), trying IRLS when that guess fits too few
rows. ``threads`` spreads a batch over cores.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import qr

from .._validation import InputError, as_int
from .base import Method, Solution, Window, register_method
from .certificate import CERT_RTOL, certify_l1
from .lad import LAD
from .result import DecodeStatus

__all__ = [
    "FastLAD",
    "FastSolution",
    "BatchSolution",
    "ZERO_RTOL",
    "DEFAULT_MAX_PIVOTS",
    "DEFAULT_IRLS_ITERS",
    "solve_lad",
    "certify_l1_many",
]

#: A residual ``|r_i − φ_iᵀx| ≤ ZERO_RTOL · ‖r‖∞`` counts as zero (the row is fitted exactly).
ZERO_RTOL = 1e-9
#: The dual simplex accepts ``|w_B| ≤ 1 + BOUND_TOL`` as feasible (the certificate re-checks).
BOUND_TOL = 1e-10
#: Pivot limit of the dual simplex per window before falling back to HiGHS.
DEFAULT_MAX_PIVOTS = 100
#: IRLS steps used to predict the zero-residual rows of a window with no previous solution.
DEFAULT_IRLS_ITERS = 4
#: Rounds of the bounded least-squares active set on the zero-residual rows (measured at the
#: paper's setting: 2 rounds certify 19% of windows by prediction, 4 rounds 27%).
_CLAMP_ROUNDS = 4
#: Semismooth Newton steps of the compiled path's witness search on a degenerate vertex (measured
#: at the paper's setting: 4 steps certify 56% of streamed windows by prediction, 8 steps 62%).
NEWTON_ITERS = 8
#: Pricing of the compiled dual simplex: 1 = exact dual steepest edge (about 30% fewer pivots than
#: 0 = most violated bound at the paper's setting).
PRICING = 1
#: The explicit basis inverse of the dual simplex is refactored (re-solved) every this many pivots.
_REFACTOR_EVERY = 16
_TINY = np.finfo(float).tiny
#: Relative size of the cost perturbation in the dual simplex.
PERTURB_RTOL = 1e-7
_PERTURB_CACHE: dict[int, np.ndarray] = {}


def _perturbation(rows: int) -> np.ndarray:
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
    """One window's answer from :func:`solve_lad` (internal; carries the warm-start state)."""

    x0: np.ndarray
    attack: np.ndarray
    w: np.ndarray | None
    basis: np.ndarray | None
    status: DecodeStatus
    path: str
    message: str
    gap: float
    pivots: int
    #: rows fitted exactly (to ``ZERO_RTOL``); -1 when not counted
    zeros: int = -1
    #: ``‖attack‖₁`` and ``‖r‖∞`` when the compiled kernel computed them (NaN otherwise)
    objective: float = float("nan")
    r_inf: float = float("nan")


@dataclass(frozen=True, slots=True)
class BatchSolution:
    """Many windows' answers from :meth:`FastLAD.solve_batch` (axis 0 indexes the window)."""

    x0: np.ndarray
    attack: np.ndarray
    status: tuple[DecodeStatus, ...]
    path: tuple[str, ...]
    message: tuple[str, ...]
    gap: np.ndarray


# -- the certificate, batched ---------------------------------------------------------------------
def certify_l1_many(Phi, R, X, E, W, rtol: float = CERT_RTOL):
    """Vectorised :func:`certify_l1` over rows of ``R, X, E, W``; returns ``(ok, gap)`` arrays.

    The figures are the same as :func:`certify_l1`'s, window by window.
    """
    r_inf = np.maximum(np.abs(R).max(axis=1), _TINY)
    r_one = np.maximum(np.abs(R).sum(axis=1), _TINY)
    col_scale = max(float(np.abs(Phi).sum(axis=0).max(initial=0.0)), _TINY)
    reconstruction = np.abs(X @ Phi.T + E - R).max(axis=1) / r_inf
    dual_inf = np.abs(W @ Phi).max(axis=1) / col_scale
    bound = np.maximum(np.abs(W).max(axis=1) - 1.0, 0.0)
    gap = np.abs(np.abs(E).sum(axis=1) - np.einsum("ij,ij->i", R, W)) / r_one
    ok = (reconstruction <= rtol) & (dual_inf <= rtol) & (bound <= rtol) & (gap <= rtol)
    return ok, gap


# -- one window -----------------------------------------------------------------------------------
def _clamp_dual(Phi_Z: np.ndarray, h: np.ndarray, wz: np.ndarray):
    """A ``w_Z`` with ``Φ_Zᵀ w_Z = h`` and ``|w_Z| ≤ 1``, or None if the active set finds none.

    Starts from the minimum-norm solution ``wz = Φ_Z (Φ_ZᵀΦ_Z)⁻¹ h``; entries beyond the box are
    clamped at ±1 and the rest re-solved, for a few rounds (a bounded least-squares active set).
    """
    n = Phi_Z.shape[1]
    wz = wz.copy()
    free = np.ones(wz.size, dtype=bool)
    for _ in range(_CLAMP_ROUNDS):
        over = free & (np.abs(wz) > 1.0)
        if not over.any():
            return wz
        wz[over] = np.sign(wz[over])
        free &= ~over
        if free.sum() < n:
            return None
        F = Phi_Z[free]
        rhs = h - Phi_Z[~free].T @ wz[~free]
        try:
            wz[free] = F @ np.linalg.solve(F.T @ F, rhs)
        except np.linalg.LinAlgError:
            return None
    return wz if np.abs(wz).max(initial=0.0) <= 1.0 else None


def _predict_certify(Phi: np.ndarray, r: np.ndarray, x: np.ndarray, ztol: float):
    """Fit ``x`` on the rows it fits to ``ztol`` and try the minimum-norm dual there.

    Returns ``(x, residual, w, zero_rows)``; ``w`` is None when no witness was found.
    """
    n = Phi.shape[1]
    res = r - Phi @ x
    Z = np.abs(res) <= ztol
    if Z.sum() < n:
        return x, res, None, Z
    Phi_Z = Phi[Z]
    s = np.sign(res)
    s[Z] = 0.0
    G = Phi_Z.T @ Phi_Z
    h = -(Phi.T @ s)  # Φ_Zᵀ w_Z = −Φ_Nᵀ sign(res_N)
    try:
        # refit on Z (removes the prediction's rounding) and the min-norm dual, one factorisation
        y = np.linalg.solve(G, np.column_stack([Phi_Z.T @ res[Z], h]))
    except np.linalg.LinAlgError:
        return x, res, None, Z
    x = x + y[:, 0]
    res = r - Phi @ x
    wz = Phi_Z @ y[:, 1]
    if np.abs(wz).max() > 1.0:
        wz = _clamp_dual(Phi_Z, h, wz)
    if wz is None:
        return x, res, None, Z
    s[Z] = wz
    return x, res, s, Z


def _pick_basis(Phi: np.ndarray, score: np.ndarray, preferred: np.ndarray | None = None):
    """``n`` well-conditioned rows, favouring small ``score`` (|residual|) and ``preferred`` rows.

    Pivoted QR on the ``3n`` best candidates' rows picks an independent, well-conditioned set.
    """
    rows, n = Phi.shape
    key = score.copy()
    if preferred is not None and preferred.size:
        key[preferred] = -1.0
    k = min(rows, 3 * n)
    cand = np.argpartition(key, k - 1)[:k] if k < rows else np.arange(rows)
    cand = cand[np.argsort(key[cand], kind="stable")]
    _, R, piv = qr(Phi[cand].T, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    if diag.size < n or diag[n - 1] <= 1e-12 * diag[0]:
        _, R, piv = qr(Phi.T, mode="economic", pivoting=True)  # any independent rows at all
        return piv[:n].astype(np.intp)
    return cand[piv[:n]].astype(np.intp)


def _dual_simplex(Phi: np.ndarray, r: np.ndarray, basis: np.ndarray, max_pivots: int, ztol: float):
    """Bounded dual simplex with bound-flipping ratio test on ``max rᵀw, Φᵀw = 0, |w| ≤ 1``.

    Returns ``(basis, w, pivots, ok)``; ``w`` is the final vertex (nonbasic at ±1).
    """
    rows, n = Phi.shape
    # perturb the costs r to break the degeneracy of zero-residual rows (HiGHS does the same in
    # its dual simplex): the final basis and bounds certify the unperturbed program when the
    # perturbation is below every nonzero residual, which the certificate then checks
    scale = max(float(np.abs(r).max(initial=0.0)), _TINY)
    r = r + (PERTURB_RTOL * scale) * _perturbation(rows)
    B = basis.copy()
    eye = np.eye(n)
    try:
        Binv = np.linalg.solve(Phi[B], eye)  # Φ_B⁻¹ (product-form updates, refactored often)
    except np.linalg.LinAlgError:
        return B, None, 0, False
    x = Binv @ r[B]
    res = r - Phi @ x
    res[B] = 0.0
    u = np.where(res >= 0.0, 1.0, -1.0)  # nonbasic bounds: dual feasible (res·u ≥ 0)
    u[B] = 0.0
    PhiT = Phi.T
    for pivot in range(max_pivots + 1):
        wB = -(Binv.T @ (PhiT @ u))  # Φ_Bᵀ w_B = −Φ_Nᵀ u_N
        viol = np.abs(wB) - 1.0
        lv = int(np.argmax(viol))
        if viol[lv] <= BOUND_TOL:
            w = u.copy()
            w[B] = wB
            return B, w, pivot, True
        if pivot == max_pivots:
            break
        sigma = 1.0 if wB[lv] > 0 else -1.0
        d = -sigma * Binv[:, lv]  # x moves along d: row l's residual becomes σ-signed
        alpha = Phi @ d
        alpha[B] = 0.0
        # breakpoints: nonbasic j whose residual moves towards (and through) zero
        cand = np.flatnonzero(u * alpha > 0.0)
        if cand.size == 0:
            return B, None, pivot, False
        t = np.maximum(res[cand] / alpha[cand], 0.0)
        order = np.argsort(t, kind="stable")
        cum = np.cumsum(2.0 * np.abs(alpha[cand[order]]))
        k = int(np.searchsorted(cum, viol[lv], side="left"))
        if k >= cand.size:
            return B, None, pivot, False  # dual ray: numerical trouble (the LAD optimum exists)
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
        if (pivot + 1) % _REFACTOR_EVERY == 0:
            try:
                Binv = np.linalg.solve(Phi[B], eye)
            except np.linalg.LinAlgError:
                return B, None, pivot + 1, False
            x = Binv @ r[B]
            res = r - Phi @ x
            res[B] = 0.0
        else:
            z = Phi[q] @ Binv  # replace row l of Φ_B by φ_q: Binv ← Binv − c (z − e_l)/z_l
            c = Binv[:, lv].copy()
            zl = z[lv]
            if abs(zl) <= 1e-14 * max(np.abs(z).max(), _TINY):
                return B, None, pivot + 1, False
            z[lv] -= 1.0
            Binv -= np.outer(c / zl, z)
    return B, None, max_pivots, False


def _certified(Phi, r, x, w, path, pivots, basis, rtol):
    attack = r - Phi @ x
    cert = certify_l1(Phi, r, x, attack, w, rtol)
    if not cert.ok:
        return None
    return FastSolution(x, attack, w, basis, DecodeStatus.OPTIMAL, path, cert.message, cert.gap,
                        pivots)


def irls_start(Phi: np.ndarray, r: np.ndarray, iters: int = DEFAULT_IRLS_ITERS) -> np.ndarray:
    """A cold-start guess of the LAD ``x``: a few iteratively reweighted least-squares steps."""
    scale = max(float(np.abs(r).max(initial=0.0)), _TINY)
    x = np.linalg.lstsq(Phi, r, rcond=None)[0]
    for _ in range(iters):
        wts = 1.0 / np.maximum(np.abs(r - Phi @ x), 1e-12 * scale)
        Pw = Phi * wts[:, None]
        try:
            x = np.linalg.solve(Phi.T @ Pw, Pw.T @ r)
        except np.linalg.LinAlgError:
            break
    return x


def solve_lad(
    Phi: np.ndarray,
    r: np.ndarray,
    *,
    x_guess: np.ndarray | None = None,
    basis_guess: np.ndarray | None = None,
    max_pivots: int = DEFAULT_MAX_PIVOTS,
    irls_iters: int = DEFAULT_IRLS_ITERS,
    rtol: float = CERT_RTOL,
) -> FastSolution | None:
    """Certified ``min_x ‖r − Φx‖₁`` by the fast path, or None if it could not certify.

    Parameters
    ----------
    Phi : ndarray, shape (rows, n)
    r : ndarray, shape (rows,)
    x_guess : ndarray, shape (n,), optional
        A predicted ``x`` (e.g. the previous window's, propagated). Default: IRLS from scratch.
    basis_guess : ndarray of int, optional
        Rows predicted to be in the optimal basis (e.g. the previous window's, shifted).
    """
    rows, n = Phi.shape
    scale = max(float(np.abs(r).max(initial=0.0)), _TINY)
    ztol = ZERO_RTOL * scale
    x = irls_start(Phi, r, irls_iters) if x_guess is None else x_guess
    res = r - Phi @ x
    # 1. a basis from the prediction, then the degenerate-aware certificate at its vertex
    B = _pick_basis(Phi, np.abs(res), basis_guess)
    try:
        x = np.linalg.solve(Phi[B], r[B])
    except np.linalg.LinAlgError:
        pass
    x, res, w, _ = _predict_certify(Phi, r, x, ztol)
    if w is not None:
        sol = _certified(Phi, r, x, w, "fast-predict", 0, B, rtol)
        if sol is not None:
            return sol
    # 2. dual simplex from the predicted basis
    B, w, pivots, ok = _dual_simplex(Phi, r, B, max_pivots, ztol)
    if not ok:
        return None
    try:
        x = np.linalg.solve(Phi[B], r[B])
    except np.linalg.LinAlgError:
        return None
    sol = _certified(Phi, r, x, w, "fast-simplex", pivots, B, rtol)
    if sol is None:
        # the final vertex is degenerate and rounding spoilt the basis dual: try the Z witness
        x2, _, w2, _ = _predict_certify(Phi, r, x, ztol)
        if w2 is not None:
            sol = _certified(Phi, r, x2, w2, "fast-simplex", pivots, B, rtol)
    return sol


#: Message of an answer certified inside the compiled kernels (the figures: ``gap`` and the
#: tolerance; :func:`certify_l1` reports all four for the numpy path).
_CERT_MESSAGE = (
    f"certified l1 optimum: duality gap, dual infeasibility and bound violation within "
    f"{CERT_RTOL:.0e}"
)


def _shift_matrix(window: Window) -> np.ndarray | None:
    """``A`` with ``Φ[p:] = Φ[:−p] A`` for a complete window of an LTI system, else None.

    It propagates a window's ``x0`` to the next window of the same trajectory (the batch's
    guess for consecutive windows); None when the window has missing rows or ``Φ[:−p]`` does
    not have rank n.
    """
    Phi, p = window.Phi, window.n_sensors
    rows, n = Phi.shape
    if rows != window.horizon * p or rows - p < n:
        return None
    A, _, rank, _ = np.linalg.lstsq(Phi[:-p], Phi[p:], rcond=None)
    atol = 1e-10 * np.abs(Phi).max()
    if rank < n or not np.allclose(Phi[:-p] @ A, Phi[p:], rtol=1e-8, atol=atol):
        return None
    return np.ascontiguousarray(A)


def _numba_threads() -> int:
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def _load_numba():
    """The compiled kernels, or None when numba is not installed (the numpy path then runs)."""
    try:
        from . import _fast_numba
    except ImportError:
        return None
    return _fast_numba


#: ``engine=`` values: ``"auto"`` uses numba when it is installed, else numpy.
ENGINES = ("auto", "numpy", "numba")


@register_method
class FastLAD(Method):
    """``method="fast"``: exact LAD by predicted basis + dual simplex, certified, HiGHS fallback.

    Parameters
    ----------
    window : Window
    max_pivots : int, optional
        Dual simplex pivot limit per window before HiGHS takes over (default 100).
    irls_iters : int, optional
        IRLS steps that predict a cold window's zero-residual rows (default 4).
    engine : {"auto", "numpy", "numba"}, optional
        ``"numba"`` runs the compiled kernels of :mod:`secest.decoders._fast_numba` (the optional
        extra ``secest[fast]``); ``"numpy"`` the same algorithm in numpy; ``"auto"`` (default)
        numba when installed. Both certify every answer the same way.
    threads : int, optional
        Threads for :meth:`solve_batch` with numba (default 1: one core). More split the batch
        into that many contiguous runs of windows decoded in parallel (capped at numba's
        thread count).

    Raises
    ------
    InputError
        For a negative option, an unknown engine, or ``engine="numba"`` without numba.
    """

    name = "fast"
    exact_l1 = True
    options = ("max_pivots", "irls_iters", "engine", "threads")

    def __init__(
        self,
        window: Window,
        max_pivots: int = DEFAULT_MAX_PIVOTS,
        irls_iters: int = DEFAULT_IRLS_ITERS,
        engine: str = "auto",
        threads: int = 1,
    ) -> None:
        super().__init__(window)
        self.max_pivots = as_int("max_pivots", max_pivots, low=0)
        self.irls_iters = as_int("irls_iters", irls_iters, low=0)
        self.threads = as_int("threads", threads, low=1)
        if engine not in ENGINES:
            raise InputError(f"engine must be one of {list(ENGINES)}; got {engine!r}")
        kernels = _load_numba() if engine != "numpy" else None
        if engine == "numba" and kernels is None:
            raise InputError("engine='numba' needs numba: pip install 'secest[fast]'")
        self._k = kernels
        self.engine = "numba" if kernels is not None else "numpy"
        self._fallback: LAD | None = None
        Phi = np.ascontiguousarray(window.Phi)
        self._Phi = Phi
        self._col_scale = max(float(np.abs(Phi).sum(axis=0).max(initial=0.0)), _TINY)
        if kernels is not None:
            rows, n = Phi.shape
            self._PhiT = np.ascontiguousarray(Phi.T)
            self._pert = PERTURB_RTOL * _perturbation(rows)
            self._iopt = np.array([self.max_pivots, self.irls_iters, NEWTON_ITERS, PRICING],
                                  np.int64)
            self._fopt = np.array([ZERO_RTOL, BOUND_TOL, CERT_RTOL])
            self._shift = _shift_matrix(window)

    def _highs(self, r: np.ndarray) -> Solution:
        if self._fallback is None:
            self._fallback = LAD(self.window)
        sol = self._fallback.solve(r)
        return Solution(sol.x0, sol.status, sol.message, "highs-fallback", sol.attack, sol.gap)

    def _numba_one(self, r, x_guess, x_alt=None) -> FastSolution | None:
        k = self._k
        rows, n = self._Phi.shape
        x = np.empty(n)
        w = np.empty(rows)
        attack = np.empty(rows)
        basis = np.empty(n, np.int64)
        figs = np.empty(6)
        use = x_guess is not None
        use_alt = x_alt is not None
        code, pivots, zeros = k.window_kernel(
            self._Phi, self._PhiT, self._pert, r, x_guess if use else x, use,
            x_alt if use_alt else x, use_alt, self._iopt, self._fopt, self._col_scale,
            x, w, attack, basis, figs,
        )
        # the kernel certified its answer; re-check its figures here (they are the certificate)
        if code == k.FAILED or not max(figs[1], figs[2], figs[3]) <= CERT_RTOL:
            return None
        gap, obj, r_inf = float(figs[3]), float(figs[4]), float(figs[5])
        if code == k.PREDICTED:
            return FastSolution(x, attack, w, None, DecodeStatus.OPTIMAL, "fast-predict",
                                _CERT_MESSAGE, gap, 0, int(zeros), obj, r_inf)
        return FastSolution(x, attack, w, basis, DecodeStatus.OPTIMAL, "fast-simplex",
                            _CERT_MESSAGE, gap, int(pivots), int(zeros), obj, r_inf)

    def solve_warm(
        self,
        r: np.ndarray,
        x_guess: np.ndarray | None = None,
        basis_guess: np.ndarray | None = None,
        x_alt: np.ndarray | None = None,
        numba_tried: bool = False,
    ) -> tuple[Solution, FastSolution | None]:
        """Decode ``r`` from a prediction; also returns the fast path's state (None on fallback).

        ``x_guess`` is a predicted ``x0``; ``basis_guess`` rows (indices into the window's rows)
        predicted to be fitted exactly (numpy engine); ``x_alt`` (numba engine) an ``x`` whose
        best-fitted rows seed the dual simplex when the prediction does not certify. All only
        steer the search: the answer is certified. ``numba_tried``: the compiled kernel already
        failed on ``r`` (go straight to the numpy path, then HiGHS).
        """
        fast = None
        if self._k is not None and not numba_tried:
            fast = self._numba_one(r, x_guess, x_alt)
        if fast is None:
            fast = solve_lad(
                self._Phi, r, x_guess=x_guess, basis_guess=basis_guess,
                max_pivots=self.max_pivots, irls_iters=self.irls_iters,
            )
        if fast is None:
            return self._highs(r), None
        sol = Solution(fast.x0, fast.status, fast.message, fast.path, fast.attack, fast.gap)
        return sol, fast

    def solve(self, r: np.ndarray) -> Solution:
        return self.solve_warm(r)[0]

    # -- many windows at once -------------------------------------------------------------------
    def _products(self) -> np.ndarray:
        """Row outer products ``φ_i φ_iᵀ`` flattened, (rows, n²): ``Gram(wts) = wts @ P``."""
        P = getattr(self, "_P", None)
        if P is None:
            Phi = self.window.Phi
            P = np.einsum("ki,kj->kij", Phi, Phi).reshape(Phi.shape[0], -1)
            self._P = P
        return P

    def solve_batch(self, R: np.ndarray, X_guess: np.ndarray | None = None) -> BatchSolution:
        """Decode rows of ``R`` (N, rows) at once.

        With numba, one compiled loop runs the whole fast path and the certificate window after
        window; when ``X_guess`` is not given and the window is complete, each window is first
        guessed from the previous exact fit in the batch propagated one step (right when the
        batch holds consecutive windows of one trajectory; otherwise the guess fits too few rows
        and IRLS runs), and ``threads > 1`` decodes contiguous runs of windows in parallel. With
        numpy, the prediction (IRLS, or ``X_guess``), the basis solve, the degenerate-aware dual
        and the certificate run as stacked operations over all windows; windows that do not
        certify there go through :func:`solve_lad`'s dual simplex one by one. Either way, what
        still fails goes to HiGHS.
        """
        R = np.ascontiguousarray(R, dtype=float)
        if self._k is not None:
            return self._numba_batch(R, X_guess)
        return self._numpy_batch(R, X_guess)

    def _numba_batch(self, R: np.ndarray, X_guess: np.ndarray | None) -> BatchSolution:
        k = self._k
        Phi = self._Phi
        N, rows = R.shape
        n = Phi.shape[1]
        X = np.empty((N, n))
        W = np.empty((N, rows))
        E = np.empty((N, rows))
        bases = np.empty((N, n), np.int64)
        codes = np.zeros(N, np.int64)
        pivots = np.empty(N, np.int64)
        zeros = np.empty(N, np.int64)
        fig = np.full((N, 4), np.inf)
        use = X_guess is not None
        XG = np.ascontiguousarray(X_guess, dtype=float) if use else X
        use_shift = self._shift is not None and not use
        A_shift = self._shift if self._shift is not None else np.eye(n)
        args = (Phi, self._PhiT, self._pert, R, XG, use, A_shift, use_shift, self._iopt,
                self._fopt, self._col_scale, X, W, E, bases, codes, pivots, zeros, fig)
        chunks = min(self.threads, _numba_threads(), N)
        if chunks > 1:
            k.batch_kernel_parallel(*args, chunks)
        else:
            k.batch_kernel(*args)
        ok = (codes != k.FAILED) & (fig[:, 1:] <= CERT_RTOL).all(axis=1)
        gap = fig[:, 3].copy()
        status = [DecodeStatus.OPTIMAL] * N
        path = np.where(codes == k.PREDICTED, "fast-predict", "fast-simplex").tolist()
        message = [_CERT_MESSAGE] * N
        for i in np.flatnonzero(~ok):
            sol, _ = self._numpy_then_highs(R[i])
            X[i] = sol.x0
            E[i] = sol.attack if sol.attack is not None else R[i] - Phi @ sol.x0
            status[i], path[i], message[i], gap[i] = sol.status, sol.path, sol.message, sol.gap
        return BatchSolution(X, E, tuple(status), tuple(path), tuple(message), gap)

    def _numpy_then_highs(self, r: np.ndarray) -> tuple[Solution, FastSolution | None]:
        fast = solve_lad(self._Phi, r, max_pivots=self.max_pivots, irls_iters=self.irls_iters)
        if fast is None:
            return self._highs(r), None
        return Solution(fast.x0, fast.status, fast.message, fast.path, fast.attack, fast.gap), fast

    def _numpy_batch(self, R: np.ndarray, X_guess: np.ndarray | None) -> BatchSolution:
        Phi = self.window.Phi
        N, rows = R.shape
        n = Phi.shape[1]
        P = self._products()
        scale = np.maximum(np.abs(R).max(axis=1), _TINY)
        ztol = (ZERO_RTOL * scale)[:, None]
        X = np.empty((N, n))
        ok = np.zeros(N, dtype=bool)
        try:
            if X_guess is None:
                X = np.linalg.lstsq(Phi, R.T, rcond=None)[0].T
                for _ in range(self.irls_iters):
                    Wt = 1.0 / np.maximum(np.abs(R - X @ Phi.T), 1e-12 * scale[:, None])
                    G = (Wt @ P).reshape(N, n, n)  # Φᵀ diag(wt) Φ
                    X = np.linalg.solve(G, ((Wt * R) @ Phi)[:, :, None])[:, :, 0]
            else:
                X = np.array(X_guess, dtype=float, copy=True)
            # basis: the n rows each window fits best, solved exactly
            Bidx = np.argpartition(np.abs(R - X @ Phi.T), n - 1, axis=1)[:, :n]
            X = np.linalg.solve(Phi[Bidx], np.take_along_axis(R, Bidx, axis=1)[:, :, None])[:, :, 0]
            Res = R - X @ Phi.T
            Z = np.abs(Res) <= ztol
            S = np.where(Z, 0.0, np.sign(Res))
            G = (Z.astype(float) @ P).reshape(N, n, n)  # Φ_ZᵀΦ_Z
            rhs = np.stack([(Res * Z) @ Phi, -(S @ Phi)], axis=2)  # refit; Φ_Zᵀw_Z = −Φ_Nᵀ s_N
            Y = np.linalg.solve(G, rhs)
            X = X + Y[:, :, 0]
            Wz = (Y[:, :, 1] @ Phi.T) * Z
            W = S + Wz
            E = R - X @ Phi.T
            ok, gap = certify_l1_many(Phi, R, X, E, W)
            ok &= Z.sum(axis=1) >= n
        except np.linalg.LinAlgError:
            ok[:] = False  # a singular stack: decode window by window below
            E = np.zeros_like(R)
            gap = np.full(N, np.nan)
        status = [DecodeStatus.OPTIMAL] * N
        path = ["fast-predict"] * N
        message = [f"certified l1 optimum (batched certificate, tolerance {CERT_RTOL:.0e})"] * N
        for i in np.flatnonzero(~ok):
            sol, _ = self.solve_warm(R[i])
            X[i] = sol.x0
            E[i] = sol.attack if sol.attack is not None else R[i] - Phi @ sol.x0
            status[i], path[i], message[i], gap[i] = sol.status, sol.path, sol.message, sol.gap
        return BatchSolution(X, E, tuple(status), tuple(path), tuple(message), gap)
