"""Exact sparsest (l0) decoding for attack sets that change every step, or a window budget.

``method="l0"`` finds the ``x0`` that explains the window with at most ``q`` inconsistent
sensors per step, by enumerating candidate clean rows at a few steps, and reports the sparsest
explanation only when it is unique. Unlike the l1 program it keeps Theorem 1's guarantee at the
bound ``q = ⌈p/2 − 1⌉`` (and against adversaries that defeat l1 there).

The search
----------
At every step ``k`` with ``m_k`` observed sensors at least ``m_k − q`` are clean. Pick steps
``k1, k2, …`` (greedily, for conditioning) and at each one a subset of ``m_k − q`` of its rows;
a *leaf* is a combination of such subsets whose stacked rows ``Φ_S`` have rank ``n`` and at
least ``REDUNDANCY`` more rows than ``n``. Every valid ``x0`` is consistent with all rows of at
least one leaf, and a leaf's rows determine it, so evaluating every leaf finds **all** valid
``x0``: exhaustive, hence uniqueness is decided, not guessed.

The tree of leaves depends only on the window's shape, so it is built once per ``Window`` and
level (for ``n = 10, p = 5, q = 2``: 10⁴ leaves of 12 rows). Per window the work is:

1. *leaf test*: ``‖L_S r_S‖∞ ≤ LEAF_FACTOR · tol`` with ``L_S`` an orthonormal basis of the
   left null space of ``Φ_S`` (precomputed) — one batched matrix–vector product; a leaf
   holding an attacked row fails it unless the attack happens to be consistent with the others;
2. *verification* of the survivors, best leaf-test score first: ``x = Φ_S⁺ r_S``, residuals of
   all rows, refit by least squares on the rows within a threshold that shrinks to ``tol``
   (``REFIT_SCHEDULE``, with a user ``tol``), count inconsistent rows per step; a survivor
   whose rows a known explanation already fits within ``tol`` is skipped (it shares a
   rank-``n`` set of clean rows with it: the same explanation, see below);
3. the survivors whose every step has at most ``q'`` inconsistent rows are the explanations.

Levels ``q' = 0, 1, …, q`` are tried in turn and the first level with an explanation is used
(cheap levels first; by Theorem 1 no sparser spurious explanation exists inside the bound).

Theorem-1 shortcut
------------------
When ``secest.analyze`` says Theorem 1 applies to the window's system (``A`` and ``C`` are read
back from Φ), ``q ≤ max_correctable`` and ``T ≥`` its horizon, condition (iii) holds:
``|supp(Φz)| > 2qT`` for every ``z ≠ 0``, i.e. every set of ``(p − 2q)T`` rows of Φ has rank
``n``. Two explanations with at most ``q`` attacked sensors per step both call clean at least
``p − 2q`` rows of every step, and their difference ``z`` has ``Φz = 0`` there, so ``z = 0``: the
first explanation verified is the only one, and the search stops there (path unchanged,
``l0-level{q'}``). With a tolerance the same argument gives ``|Φz| ≤ 2·tol`` on those rows, so
the explanation is unique *up to the tolerance*: ``‖z‖ ≤ 2·tol·√rows / σ`` with ``σ`` the
smallest singular value of such a row set. That bound is small on well-conditioned systems
and large where a state is barely seen by the sensors left clean (the quadrotor's x axis when
``p_x`` is attacked at every step: no estimator recovers it better than the noise allows, and the
shortcut then returns one point of that noise-level set). With a user ``tol`` that point is
polished: clean rows whose deleted residual ``res_j / (1 − h_jj)`` exceeds ``tol`` (rows that pin
``x0`` themselves, which an equally valid explanation calls attacked) are dropped and ``x0`` is
refitted, which approximates the exhaustive search's fit on the rows *all* explanations call
clean (below). Only complete windows (no missing entries) use the shortcut; ``exhaustive=True``
turns it off.

Warm start
----------
:meth:`L0.solve_guess` refits a guessed ``x0`` (the previous window's ``x0`` propagated one step,
as ``StreamingDecoder`` passes it) on the rows it explains. If that is an explanation it is the
answer under the shortcut (path ``l0-guess``), and otherwise it seeds the search so that every
leaf it explains is skipped; a wrong guess only costs one refit. On numba a stream's update is
one compiled call where the warm start answers (:meth:`L0.stepper`,
:mod:`secest.decoders.l0_step`); the search is :mod:`secest.decoders.l0_search`.

Ties and noise (the exhaustive search)
--------------------------------------
Two explanations are *the same* when the rows both call clean have rank ``n``: noise-free this
means they are equal (``Φ_K z = 0`` with ``Φ_K`` of full rank), with a tolerance it means they
differ only within the tolerance-level ambiguity of those rows. Explanations are grouped so
(each joins the first group whose common clean rows keep rank ``n`` with it). The answer is the
group of the sparsest explanation (fewest inconsistent rows at that level); if another group
ties with it, the status is ``NOT_UNIQUE`` and ``x0`` is NaN — genuinely different explanations,
whose common clean rows do not determine ``x0``. When the winning group has several members its
answer is the least-squares fit on the rows *all* of them call clean (none of them then biases
``x0`` by fitting an attacked row that happens to fall within ``tol``), provided that fit has at
most ``q'`` rows per step beyond ``2·tol``; the message gives the spread ``2·tol·√rows/σ_min``.

Engines
-------
The verification (refits, the polish, the loop over a level's survivors) is written in numpy
here, the reference, and compiled by numba in :mod:`secest.decoders._numba_l0` (``engine=``:
``"auto"`` uses numba when it is installed). The kernels take the numpy path's decisions; a
row stack whose full rank they cannot certify (numpy decides rank by singular values, the
kernels' QR does not give them) is handed back to the numpy methods, which decide it.

Window budget
-------------
With ``budget=K`` instead of ``q``: see :mod:`secest.decoders.l0_budget`.

Thresholds
----------
``tol`` (option, absolute) is the residual below which a row counts as consistent; default
``L0_RTOL · ‖r‖∞`` (noise-free data). With measurement noise of standard deviation ``σ`` pass
``tol ≈ 4σ`` (and ``attack_tol`` a little above it to ``SecureDecoder`` so ``attacked`` uses
a similar cut). The leaf test uses ``LEAF_FACTOR · tol`` because ``L_S r_S`` sums several
noisy rows.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import InputError, as_float, as_int
from .base import Guess, Method, Solution, Window, register_method
from .l0_budget import BudgetSearch
from .l0_explanation import REFIT_SCHEDULE, Explanation, failed_solution
from .l0_guarantee import budget_form, theorem1
from .l0_search import explanations
from .l0_step import L0Step, single_message
from .l0_tree import (
    LEAF_FACTOR,
    MAX_LEAVES,
    RANK_RTOL,
    REDUNDANCY,
    TINY,
    BudgetExceeded,
    Level,
    full_rank,
    step_order,
)
from .result import DecodeStatus

__all__ = [
    "L0", "L0_RTOL", "LEAF_FACTOR", "REDUNDANCY", "MAX_LEAVES", "RANK_RTOL", "REFIT_SCHEDULE",
    "REFIT_ITERS",
]

#: Default consistency threshold relative to the window's ``‖r‖∞`` (noise-free data).
L0_RTOL = 1e-6
#: Most least-squares refits per candidate.
REFIT_ITERS = 8
#: Rounds of the deleted-residual polish of an answer found under Theorem 1.
POLISH_ROUNDS = 3
#: The compiled kernels hand a stack back to numpy unless ``1/(‖R‖_F‖R⁻¹‖_F)`` (a lower bound
#: of its ``σ_min/σ_max``) exceeds this: above ``RANK_RTOL`` and ``lstsq``'s ``rcond``.
CERT_RATIO = 10 * RANK_RTOL
#: ``engine=`` values: ``"auto"`` uses numba when it is installed, else numpy.
ENGINES = ("auto", "numpy", "numba")


def _load_kernels():
    """The compiled kernels, or None when numba is not installed (the numpy path then runs)."""
    try:
        from . import _numba_l0
    except ImportError:
        return None
    return _numba_l0


@register_method
class L0(Method):
    """``method="l0"``: exact sparsest decoding, exhaustive over candidate clean rows.

    Options
    -------
    q : int, optional
        Largest number of attacked sensors per step to explain the window with. Default
        ``max_correctable(n_sensors) = ⌈p/2 − 1⌉``.
    tol : float, optional
        Absolute residual below which a row is consistent. Default ``L0_RTOL · ‖r‖∞``.
    max_leaves : int, optional
        Search budget per level (default ``MAX_LEAVES``); a level that needs more is not searched
        and the window gets ``SOLVER_FAILED`` if no cheaper level explains it.
    exhaustive : bool, optional
        Search every leaf even where Theorem 1 makes the first explanation found the only one
        (see the module notes). Default False.
    budget : int, optional
        Explain the window with at most ``budget`` attacked entries in all, however they are
        spread over the steps (module notes, "Window budget"); excludes ``q``. Statuses then:
        ``OPTIMAL`` within Theorem 1's budget form, ``NOT_UNIQUE``/``UNCERTIFIED`` beyond it,
        ``NO_EXPLANATION`` (exhaustive search only) or ``SOLVER_FAILED`` (nothing found).

    engine : {"auto", "numpy", "numba"}, optional
        ``"numba"`` runs the verification compiled (the optional extra ``secest[fast]``),
        ``"numpy"`` the reference; ``"auto"`` (default) numba when installed. Same answers
        (module notes, "Engines").

    Statuses: ``OPTIMAL`` (the sparsest explanation is unique, up to the tolerance-level
    ambiguity described in the module notes), ``NOT_UNIQUE`` (two explanations that no set of
    common clean rows reconciles tie, or a branch leaves ``x0`` undetermined),
    ``NO_EXPLANATION`` (no ``x0`` explains the window with at most ``q`` attacked sensors per
    step at the default, noise-free tolerance: more attacks than assumed, or noise or rounding
    in the data), ``SOLVER_FAILED`` (the search budget was exceeded before an explanation was
    found, or, with a user ``tol``, the search found none: fitting each candidate clean set by
    least squares, it can miss an ``x0`` that keeps all but ``q`` rows a step within ``tol``).

    :meth:`solve_guess` tries a guessed ``x0`` first (``StreamingDecoder`` passes the previous
    window's ``x0`` propagated one step); the answer is the one :meth:`solve` would give, up to
    the tolerance-level ambiguity.
    """

    name = "l0"
    options = ("q", "tol", "max_leaves", "exhaustive", "budget", "engine")
    warm_start = True
    scale_free = property(lambda self: self.tol is None)  # a user tol is absolute

    def __init__(self, window: Window, q: object = None, tol: object = None,
                 max_leaves: object = MAX_LEAVES, exhaustive: object = False,
                 budget: object = None, engine: object = "auto") -> None:
        super().__init__(window)
        if engine not in ENGINES:
            raise InputError(f"engine must be one of {list(ENGINES)}; got {engine!r}")
        self._k = _load_kernels() if engine != "numpy" else None
        if engine == "numba" and self._k is None:
            raise InputError("engine='numba' needs numba: pip install 'secest[fast]'")
        #: ``"numba"`` or ``"numpy"``: what runs the verification
        self.engine = "numba" if self._k is not None else "numpy"
        p = window.n_sensors
        if budget is not None and q is not None:
            raise InputError(
                f"q and budget are mutually exclusive (q bounds the attacked sensors per step, "
                f"budget the attacked entries in the window); got q={q!r} and budget={budget!r}"
            )
        #: most attacked entries in the window (None: at most ``q`` per step instead)
        self.budget = None if budget is None else as_int(
            "budget", budget, low=0, high=window.rows.size)
        if q is None:
            q = math.ceil(p / 2 - 1)
        self.q = as_int("q", q, low=0, high=p - 1)
        self.tol = None if tol is None else as_float("tol", tol, low=0.0)
        self.max_leaves = as_int("max_leaves", max_leaves, low=1)
        if not isinstance(exhaustive, bool | np.bool_):
            raise InputError(f"exhaustive must be True or False; got {exhaustive!r}")
        self.exhaustive = bool(exhaustive)
        steps = window.steps
        self._steps = steps
        self._groups = [np.flatnonzero(steps == k) for k in range(window.horizon)]
        # reduceat boundaries: rows are sorted by index, hence by step
        present = [k for k in range(window.horizon) if self._groups[k].size]
        self._starts = np.array([self._groups[k][0] for k in present], dtype=np.intp)
        self._PhiT = np.ascontiguousarray(window.Phi.T)  # the kernels read Φ column-wise
        self._starts64 = self._starts.astype(np.int64)
        self._schedules: dict[tuple[float, ...], np.ndarray] = {}
        self._order = step_order(window.Phi, self._groups, window.n_states)
        self._levels: dict[int, Level | int] = {}
        #: why the first explanation found is the only one (None: search every leaf)
        self.theorem: str | None = None
        #: budget mode: Theorem 1's budget form ``(q_c, K_c = q_c·T)`` for this window, or None
        self.certified: tuple[int, int] | None = None
        if self.budget is None:
            self.theorem = None if self.exhaustive else theorem1(window, self.q)
        else:
            self.certified = budget_form(window)
            self._budget_search = BudgetSearch(self)

    def _level(self, q: int) -> Level | int:
        """The tree of level ``q``, built on first use; an int (leaves needed) if over budget."""
        if q not in self._levels:
            try:
                self._levels[q] = Level(
                    self.window.Phi, self._groups, self._order, q, self.max_leaves
                )
            except BudgetExceeded as over:
                self._levels[q] = int(over.args[0])
        return self._levels[q]

    def stepper(self, A: np.ndarray, decoder) -> L0Step | None:
        """The compiled streaming update (:class:`~secest.decoders.l0_step.L0Step`): numba
        engine, a per-step bound under Theorem 1 (where the warm start is the answer)."""
        if self._k is None or self.theorem is None or self.budget is not None:
            return None
        return L0Step(self, A, decoder, refit_iters=REFIT_ITERS, polish_rounds=POLISH_ROUNDS,
                      cert=CERT_RATIO, l0_rtol=L0_RTOL)

    # -- per window ---------------------------------------------------------------------------
    def _tol(self, r: np.ndarray) -> float:
        if self.tol is not None:
            return self.tol
        return L0_RTOL * max(float(np.abs(r).max(initial=0.0)), TINY)

    def solve(self, r: np.ndarray, guess: Guess | None = None) -> Solution:
        return self.solve_guess(r, None if guess is None else guess.x0)

    def solve_guess(self, r: np.ndarray, x_guess: np.ndarray | None) -> Solution:
        """Decode ``r``, trying ``x_guess`` (a guessed ``x0``, or None) first.

        The guess is refitted on the rows it explains and, if it is an explanation, seeds the
        search: under Theorem 1 it is the answer; otherwise every leaf it explains is skipped.
        """
        if self.budget is not None:
            return self._budget_search.solve(r, x_guess)
        n = self.window.n_states
        tol = self._tol(r)
        seed = None
        if x_guess is not None and np.all(np.isfinite(x_guess)):
            # a guess starts near its explanation: no loose first cut (it could bend x0 along a
            # weakly seen direction to fit attacked rows)
            seed, polished = self._refit_guess(np.asarray(x_guess, dtype=float), r, tol)
            if seed is not None and seed.worst > self.q:
                seed = None
            if seed is not None and self.theorem is not None:
                return self._single(seed, r, tol, "l0-guess", "the guessed x0 (refitted)",
                                    polished)
        skipped = []
        for q in range(self.q + 1):
            level = self._level(q)
            if isinstance(level, int):
                skipped.append((q, level))
                continue
            found = explanations(
                self, level, r, tol, seed if seed is not None and seed.worst <= q else None
            )
            if found is None:
                continue
            if isinstance(found, str):
                return failed_solution(n, r, DecodeStatus.NOT_UNIQUE, found)
            return found
        if skipped:
            q, need = skipped[0]
            return failed_solution(
                n, r, DecodeStatus.SOLVER_FAILED,
                f"no explanation with at most {q - 1} attacked sensors per step, and level q={q} "
                f"needs {need} candidates > max_leaves={self.max_leaves}",
            )
        if self.tol is not None:
            # a noise tolerance: each candidate clean set is fitted by least squares and refitted
            # on the rows within tol, which can miss an x0 that explains the window (one the
            # warm start of a stream finds): none found is not none exists
            return failed_solution(
                n, r, DecodeStatus.SOLVER_FAILED,
                f"no explanation with at most q={self.q} attacked sensors per step found within "
                f"the residual tolerance {tol:.3g} (with a tolerance the level search fits each "
                "candidate clean set by least squares and can miss one)",
            )
        return failed_solution(
            n, r, DecodeStatus.NO_EXPLANATION,
            f"no x0 explains the window with at most q={self.q} attacked sensors per step "
            f"(residual tolerance {tol:.3g}; with noise or rounded data pass tol ≈ 4σ)",
        )

    def _schedule(self, schedule: tuple[float, ...]) -> np.ndarray:
        arr = self._schedules.get(schedule)
        if arr is None:
            arr = self._schedules[schedule] = np.array(schedule, dtype=float)
        return arr

    def _refit(self, x: np.ndarray, r: np.ndarray, tol: float,
               schedule: tuple[float, ...] = REFIT_SCHEDULE) -> Explanation | None:
        """Refit ``x`` by least squares on the rows within ``REFIT_SCHEDULE · tol``.

        The threshold shrinks to ``tol`` and the refit stops when the set of rows settles: a
        leaf's ``x`` carries its few rows' noise, amplified along directions the leaf hardly
        sees, and a first cut at ``tol`` would throw away the clean rows that correct it.
        Compiled where the engine is numba (:func:`secest.decoders._numba_l0.refit`), else (or
        where the kernel cannot certify a stack's rank) :meth:`_refit_numpy`.
        """
        k = self._k
        if k is not None:
            N, n = self.window.Phi.shape
            xo, pred, clean = np.empty(n), np.empty(N), np.empty(N, dtype=bool)
            counts = np.empty(2, np.int64)
            code = k.refit(self._PhiT, r, x, tol, self._schedule(schedule), REFIT_ITERS,
                           CERT_RATIO, self._starts64, xo, pred, clean, counts)
            if code == k.OK:
                return Explanation(xo, pred, clean, int(counts[0]), int(counts[1]))
            if code == k.NONE:
                return None
        return self._refit_numpy(x, r, tol, schedule)

    def _refit_guess(self, x: np.ndarray, r: np.ndarray,
                     tol: float) -> tuple[Explanation | None, Explanation | None]:
        """:meth:`_refit` of a guess (no loose first cuts) and, where its answer would be
        polished (under Theorem 1 with a user ``tol``, at most ``q`` per step), the polished
        explanation too (None otherwise): one compiled call on numba, whose polish starts on
        the refit's own factorization; on numpy the polish is left to :meth:`_single`."""
        k = self._k
        if k is None:
            return self._refit(x, r, tol, (1.0,)), None
        N, n = self.window.Phi.shape
        x1, p1, c1, n1 = np.empty(n), np.empty(N), np.empty(N, dtype=bool), np.empty(2, np.int64)
        x2, p2, c2, n2 = np.empty(n), np.empty(N), np.empty(N, dtype=bool), np.empty(2, np.int64)
        within = self.q if self.theorem is not None and self.tol is not None else -1
        code, polish = k.guess(self._PhiT, r, x, tol, self._schedule((1.0,)), REFIT_ITERS,
                               CERT_RATIO, self._starts64, within, POLISH_ROUNDS, x1, p1, c1, n1,
                               x2, p2, c2, n2)
        if code == k.AMBIGUOUS:
            return self._refit_numpy(x, r, tol, (1.0,)), None
        if code == k.NONE:
            return None, None
        seed = Explanation(x1, p1, c1, int(n1[0]), int(n1[1]))
        if polish != k.OK:  # not run, or handed back: _single polishes
            return seed, None
        return seed, Explanation(x2, p2, c2, int(n2[0]), int(n2[1]))

    def _refit_numpy(self, x: np.ndarray, r: np.ndarray, tol: float,
                     schedule: tuple[float, ...]) -> Explanation | None:
        """:meth:`_refit` in numpy (the reference)."""
        Phi = self.window.Phi
        n = Phi.shape[1]
        good = None
        last = len(schedule) - 1
        for it in range(REFIT_ITERS):
            cut = schedule[min(it, last)] * tol
            consistent = np.abs(r - Phi @ x) <= cut
            if it >= last and good is not None and np.array_equal(consistent, good):
                break
            good = consistent
            if good.sum() < n:
                break
            x_new, _, rank, _ = np.linalg.lstsq(Phi[good], r[good], rcond=None)
            if rank < n:
                break
            x = x_new
        pred = Phi @ x
        clean = np.abs(r - pred) <= tol
        if clean.sum() < n:
            return None
        return self._explanation(x, pred, clean)

    def _explanation(self, x: np.ndarray, pred: np.ndarray, clean: np.ndarray) -> Explanation:
        """``x`` with its prediction and clean rows, counted per step and in all."""
        per_step = np.add.reduceat((~clean).astype(np.intp), self._starts)
        return Explanation(x, pred, clean, int(per_step.max(initial=0)), int((~clean).sum()))

    def _polish(self, e: Explanation, r: np.ndarray, tol: float) -> Explanation:
        """Drop the clean rows that the fit leaving them out predicts beyond ``tol``, and refit.

        Such a row is called clean only because it pins ``x0`` itself (its leverage is high): the
        explanation that leaves it out is as valid and calls it attacked, so it is not a row
        every explanation calls clean. The deleted residual is ``res_j / (1 − h_jj)``.
        Compiled where the engine is numba, as :meth:`_refit`.
        """
        k = self._k
        if k is not None:
            x, pred, clean = e.x.copy(), e.pred.copy(), e.clean.copy()
            counts = np.array([e.worst, e.total], np.int64)
            code = k.polish(self._PhiT, r, tol, POLISH_ROUNDS, CERT_RATIO, self._starts64, x,
                            pred, clean, counts)
            if code == k.OK:
                return Explanation(x, pred, clean, int(counts[0]), int(counts[1]))
        return self._polish_numpy(e, r, tol)

    def _polish_numpy(self, e: Explanation, r: np.ndarray, tol: float) -> Explanation:
        """:meth:`_polish` in numpy (the reference)."""
        Phi = self.window.Phi
        n = Phi.shape[1]
        keep = e.clean
        for _ in range(POLISH_ROUNDS):
            rows = np.flatnonzero(keep)
            Q = np.linalg.qr(Phi[rows])[0]
            h = np.minimum((Q * Q).sum(axis=1), 1.0 - 1e-12)
            deleted = (r[rows] - e.pred[rows]) / (1.0 - h)
            drop = np.abs(deleted) > tol
            if not drop.any():
                break
            trial = keep.copy()
            trial[rows[drop]] = False
            if not full_rank(Phi[trial], n):
                break
            x = np.linalg.lstsq(Phi[trial], r[trial], rcond=None)[0]
            pred = Phi @ x
            clean = np.abs(r - pred) <= tol
            polished = self._explanation(x, pred, clean)
            if polished.worst > e.worst:
                break
            keep = trial & clean
            e = polished
        return e

    def _single(self, e: Explanation, r: np.ndarray, tol: float, path: str,
                what: str, polished: Explanation | None = None) -> Solution:
        """The answer under Theorem 1: the first explanation found is the only one
        (``polished``: ``e`` polished already, by :meth:`_refit_guess`)."""
        if self.tol is not None:  # noise-free, an explanation's clean rows are all clean
            e = polished if polished is not None else self._polish(e, r, tol)
        msg = single_message(e.total, e.worst, what, self.theorem, tol)
        return Solution(x0=e.x, status=DecodeStatus.OPTIMAL, message=msg, path=path,
                        attack=r - e.pred)

    def _verify(self, c: np.ndarray, alive: np.ndarray, r: np.ndarray, tol: float,
                schedule: tuple[float, ...], q: int) -> Explanation | None:
        """The first survivor (rows ``c[i]``, in order, where ``alive[i]``) whose least-squares
        ``x`` refits to an explanation with at most ``q`` inconsistent rows per step, or None;
        ``alive`` is cleared up to it. Compiled where the engine is numba
        (:func:`secest.decoders._numba_l0.verify`); a survivor the kernel cannot certify is
        verified here, and the kernel goes on after it."""
        k = self._k
        while k is not None:
            N, n = self.window.Phi.shape
            x, pred, clean = np.empty(n), np.empty(N), np.empty(N, dtype=bool)
            counts = np.empty(2, np.int64)
            code = k.verify(self._PhiT, r, tol, self._schedule(schedule), REFIT_ITERS,
                            CERT_RATIO, self._starts64, q, c, alive, x, pred, clean, counts)
            if code == k.OK:
                return Explanation(x, pred, clean, int(counts[0]), int(counts[1]))
            if code == k.NONE:
                return None
            i = int(np.flatnonzero(alive)[0])  # the survivor the kernel handed back
            alive[i] = False
            e = self._leaf(c[i], r, tol, schedule)
            if e is not None and e.worst <= q:
                return e
        for i in np.flatnonzero(alive):
            alive[i] = False
            e = self._leaf(c[i], r, tol, schedule)
            if e is not None and e.worst <= q:
                return e
        return None

    def _leaf(self, rows: np.ndarray, r: np.ndarray, tol: float,
              schedule: tuple[float, ...]) -> Explanation | None:
        """The leaf's least-squares ``x`` refitted on the window (:meth:`_refit`)."""
        Phi = self.window.Phi
        x = np.linalg.lstsq(Phi[rows], r[rows], rcond=None)[0]
        return self._refit(x, r, tol, schedule)
