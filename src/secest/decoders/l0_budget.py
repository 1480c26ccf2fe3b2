"""The window-budget search of ``method="l0"`` (``budget=K``): at most ``K`` attacked entries.

Window budget
-------------
With ``budget=K`` (instead of ``q``) an explanation may attack any ``K`` entries of the window,
spread as it likes — bursts of ``2q`` or more sensors at some steps and none at others
included (the paper's remark at the end of Section III). Where Theorem 1 applies, its budget
form (``secest.analysis.certified_budget``: ``K_c = q_c·T`` for the largest ``q_c`` whose
horizon is at most ``T``) makes the first explanation verified the only one: condition (iii),
``|supp(Φz)| > 2q_cT`` for every ``z ≠ 0``, means that ``Φz`` vanishes on fewer than
``Tp − 2q_cT`` rows. Two explanations with ``t`` and ``t'`` attacked entries agree on at least
``Tp − t − t'`` rows, where their difference ``z`` has ``Φz = 0``: when ``t + t' ≤ 2K_c``,
``z = 0``. An explanation with ``t ≤ K_c`` entries is therefore the unique sparsest one (a
sparser ``t' < t`` would give ``t + t' < 2K_c``), and the search stops there (path
``l0-budget``). Beyond ``K_c`` nothing is certified: ``NOT_UNIQUE`` when two
different explanations are found, ``UNCERTIFIED`` (its ``x0``, not a success) for one.

The candidate clean sets (``n + REDUNDANCY`` rows or more), likeliest first, each put through
the same leaf test and verified on the whole window: every row of ``s`` steps with
``s·p ≥ n + REDUNDANCY`` (a burst leaves whole steps clean: for bursts of ``2q`` sensors on
half the steps most triples of steps are clean), in shuffled chunks of ``COMBO_CHUNK``; the
longest consistent run of steps at either end of the window (an attacker who spends the
budget where ``|Φz|`` is largest hits the first steps of a stable system); the per-step trees
of level ``q`` over the greedy steps and over the steps from ``T/3`` on (attacks spread over
every step, crowding the first steps). On small windows (``C(rows, n + REDUNDANCY)
≤ max_leaves``) every row subset of that size is tried instead, and finding none within the
certified budget is ``NO_EXPLANATION``. Otherwise the search is not exhaustive and "none
found" is ``SOLVER_FAILED`` with that said: a budget attack that leaves no step clean and puts
more than ``q`` entries on a search step can escape it (the coordinated attack of
``secest.attacks.budget_adversary`` does so on some windows).
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING

import numpy as np

from . import l0_tree as tree
from .base import Solution
from .l0_explanation import REFIT_SCHEDULE, Explanation, failed_solution
from .result import DecodeStatus

if TYPE_CHECKING:
    from .l0 import L0

__all__ = ["BudgetSearch"]


class BudgetSearch:
    """The candidate clean sets of one window shape (built on first use) and the search."""

    def __init__(self, method: L0) -> None:
        self.m = method
        self._combos: list[tuple[np.ndarray, np.ndarray]] | None = None
        self._chunks: list[tuple[np.ndarray, np.ndarray]] | None = None
        #: whether the search tries every row subset (small windows)
        self.exhaustive = False

    def step_combos(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Leaves made of *every* row of a few steps (built once): ``[(rows, L)]`` by size.

        ``s`` steps with ``s·p ≥ n + REDUNDANCY`` rows; all ``C(T, s)`` combinations, or
        ``max_leaves`` of them drawn with a fixed seed. A burst leaves whole steps clean.
        """
        if self._combos is None:
            Phi, n = self.m.window.Phi, self.m.window.n_states
            present = [g for g in self.m._groups if g.size]
            p = max(g.size for g in present)
            s = min(len(present), -(-(n + tree.REDUNDANCY) // p))
            total = math.comb(len(present), s)
            if total <= self.m.max_leaves:
                picks = list(itertools.combinations(range(len(present)), s))
            else:
                gen = np.random.default_rng(0)
                picks = sorted({tuple(sorted(gen.choice(len(present), s, replace=False)))
                                for _ in range(self.m.max_leaves)})
            by_size: dict[int, list[np.ndarray]] = {}
            for pick in picks:
                rows = np.concatenate([present[i] for i in pick])
                by_size.setdefault(rows.size, []).append(rows)
            self._combos = []
            gen = np.random.default_rng(1)
            for size in sorted(by_size, reverse=True):
                rows = np.array(by_size[size], dtype=np.intp)
                if size < n:
                    continue
                U, sv, _ = np.linalg.svd(Phi[rows], full_matrices=True)
                full = np.flatnonzero(tree.full_rank_sv(sv))
                # shuffled (fixed seed) and cut in chunks: the search stops at the first chunk
                # holding a verified explanation, and neighbouring combinations share steps
                full = full[gen.permutation(full.size)]
                for chunk in np.array_split(full, max(1, full.size // tree.COMBO_CHUNK)):
                    L = np.ascontiguousarray(np.swapaxes(U[chunk][:, :, n:], 1, 2))
                    self._combos.append((rows[chunk], L))
        return self._combos

    def solve(self, r: np.ndarray, x_guess: np.ndarray | None) -> Solution:
        """The sparsest explanation with at most ``budget`` attacked entries in the window.

        Candidate clean sets, cheapest and likeliest first (module notes): the guess, then
        chunks of whole-step leaves, the clean runs at the window's ends, and chunks of the
        per-step trees' leaves in turn. Each survivor of the leaf test is verified on the
        whole window. An explanation with ``t ≤ K_c = q_c·T`` attacked entries, where
        Theorem 1's budget form applies, is the unique sparsest (condition (iii)): the search
        stops there. Beyond that nothing is certified: two different explanations give
        ``NOT_UNIQUE``, one gives ``UNCERTIFIED`` (its ``x0``, not a success), none
        ``SOLVER_FAILED`` (the search is not exhaustive over budget supports).
        """
        n = self.m.window.n_states
        K = self.m.budget
        tol = self.m._tol(r)
        leaf_tol = tree.LEAF_FACTOR * tol
        schedule = REFIT_SCHEDULE if self.m.tol is not None else (1.0,)
        cert = self.m.certified
        found: list[Explanation] = []
        tried = 0

        rejected: list[Explanation] = []  # verified fits with more than K entries

        def verdict(e: Explanation | None, what: str) -> Solution | None:
            if e is None:
                return None
            if e.total > K:
                rejected.append(e)
                return None
            if cert is not None and e.total <= cert[1]:
                if self.m.tol is not None:
                    e = self.polish(e, r, tol)
                msg = (
                    f"sparsest explanation: {e.total} attacked entries (budget {K}), from {what}; "
                    f"unique by Theorem 1's budget form (q={cert[0]}: any {cert[1]} entries "
                    f"correctable, condition (iii)) up to the residual tolerance {tol:.3g}"
                )
                return Solution(x0=e.x, status=DecodeStatus.OPTIMAL, message=msg,
                                path="l0-budget", attack=r - e.pred)
            found.append(e)
            return None

        def fits(e: Explanation, c: np.ndarray) -> np.ndarray:
            # leaves whose rows a verified fit explains give that fit again: skip them
            return np.abs(r[c] - e.pred[c]).max(axis=1) <= tol

        if x_guess is not None and np.all(np.isfinite(x_guess)):
            sol = verdict(self.m._refit(np.asarray(x_guess, dtype=float), r, tol, (1.0,)),
                          "the guessed x0 (refitted)")
            if sol is not None:
                return Solution(x0=sol.x0, status=sol.status, message=sol.message,
                                path="l0-guess", attack=sol.attack)
        Phi = self.m.window.Phi
        for i, (rows_c, L_c) in enumerate(self.chunks()):
            # after the first chunk of whole steps: the clean runs at either end
            if i == 1 and not self.exhaustive:
                for rows in self.clean_ends(r, leaf_tol):
                    tried += 1
                    x = np.linalg.lstsq(Phi[rows], r[rows], rcond=None)[0]
                    sol = verdict(self.m._refit(x, r, tol, schedule), "a clean run of steps")
                    if sol is not None:
                        return sol
            for c in tree.survivors([rows_c], [L_c], r, leaf_tol):
                alive = np.ones(c.shape[0], dtype=bool)
                for e in itertools.chain(found, rejected):
                    alive &= ~fits(e, c)
                for j in range(c.shape[0]):
                    if not alive[j]:
                        continue
                    tried += 1
                    rows = c[j]
                    x = np.linalg.lstsq(Phi[rows], r[rows], rcond=None)[0]
                    e = self.m._refit(x, r, tol, schedule)
                    sol = verdict(e, "a candidate clean set")
                    if sol is not None:
                        return sol
                    if e is not None:  # now in found or rejected
                        alive &= ~fits(e, c)
        if not found and self.exhaustive and cert is not None and K <= cert[1]:
            # every explanation's clean rows (≥ rows − K) have rank n by condition (iii), so
            # one of the enumerated subsets lies inside them: none exists
            return failed_solution(
                n, r, DecodeStatus.NO_EXPLANATION,
                f"no x0 explains the window with at most budget={K} attacked entries "
                f"(every subset of {n + tree.REDUNDANCY} rows tried; residual tolerance {tol:.3g})",
            )
        if not found:
            return failed_solution(
                n, r, DecodeStatus.SOLVER_FAILED,
                f"no explanation with at most budget={K} attacked entries found ({tried} "
                f"candidate clean sets verified; the budget search tries whole clean steps and "
                f"at most q={self.m.q} attacked per search step, it is not exhaustive; residual "
                f"tolerance {tol:.3g})",
            )
        found.sort(key=lambda e: e.total)
        best = found[0]
        for e in found[1:]:
            if not tree.full_rank(Phi[best.clean & e.clean], n):
                return failed_solution(
                    n, r, DecodeStatus.NOT_UNIQUE,
                    f"distinct explanations with {best.total} and {e.total} attacked entries "
                    f"(budget {K}) fit the window: x0 is not identifiable",
                )
        limit = "Theorem 1 does not apply to this window" if cert is None else (
            f"Theorem 1 certifies {cert[1]} entries")
        return Solution(
            x0=best.x, status=DecodeStatus.UNCERTIFIED, path="l0-budget", attack=r - best.pred,
            message=(
                f"an explanation with {best.total} attacked entries (budget {K}) fits, but "
                f"{limit}: another the search did not try may fit as well"
            ),
        )

    def chunks(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Leaves of the budget search (built once): a chunk of whole-step leaves (bursts) and
        a chunk of per-step leaves (``p − q`` rows at each search step: attacks spread over
        every step) in turn."""
        if self._chunks is None:
            Phi, n = self.m.window.Phi, self.m.window.n_states
            size = min(Phi.shape[0], n + tree.REDUNDANCY)
            if math.comb(Phi.shape[0], size) <= self.m.max_leaves:
                # small windows: every row subset of that size, an exhaustive search
                rows = np.array(list(itertools.combinations(range(Phi.shape[0]), size)),
                                dtype=np.intp)
                U, sv, _ = np.linalg.svd(Phi[rows], full_matrices=True)
                full = np.flatnonzero(tree.full_rank_sv(sv))
                L = np.ascontiguousarray(np.swapaxes(U[full][:, :, n:], 1, 2))
                self._chunks = [(rows[full], L)]
                self.exhaustive = True
                return self._chunks
            # per-step trees at level q (each holds a clean leaf whenever every one of its
            # search steps has at most q attacked sensors): over the greedy steps of the whole
            # window, and over the steps from T/3 on — an attacker spending the budget where
            # |Φz| is largest crowds the first steps of a stable system (later starts give
            # trees too badly conditioned to stay within max_leaves)
            trees = [self.m._level(self.m.q)]
            for start in (self.m.window.horizon // 3,):
                late = [g if k >= start else g[:0] for k, g in enumerate(self.m._groups)]
                if start and any(g.size for g in late):
                    try:
                        trees.append(tree.Level(Phi, late, tree.step_order(Phi, late, n), self.m.q,
                                            self.m.max_leaves))
                    except tree.BudgetExceeded:
                        pass
            spread: list[list] = []
            for level in trees:
                if isinstance(level, int):
                    continue
                parts = []
                for rows, L in zip(level.rows, level.nulls, strict=True):
                    for part in np.array_split(np.arange(rows.shape[0]),
                                               max(1, rows.shape[0] // tree.COMBO_CHUNK)):
                        parts.append((rows[part], np.ascontiguousarray(L[part])))
                spread.append(parts)
            lists = [self.step_combos(), *spread]
            self._chunks = [c for group in itertools.zip_longest(*lists) for c in group
                            if c is not None]
        return self._chunks

    def clean_ends(self, r: np.ndarray, leaf_tol: float) -> list[np.ndarray]:
        """The longest consistent runs of steps at the window's start and end (bisection).

        An attacker who spends the budget where ``|Φz|`` is largest (a stable system: the first
        steps) leaves the end of the window clean, and whole-step triples there are too badly
        conditioned to pin the fast modes; the longest clean run pins them as well as the data
        can. Consistency of a run (least-squares residual within ``leaf_tol``) only grows as it
        shrinks, so bisection finds the longest one.
        """
        Phi, n = self.m.window.Phi, self.m.window.n_states
        bounds = np.append(self.m._starts, Phi.shape[0])  # rows are sorted by step
        S = self.m._starts.size
        out = []
        for rev in (False, True):
            def rows_of(m: int, rev: bool = rev) -> slice:
                return slice(bounds[S - m], None) if rev else slice(0, bounds[m])

            def consistent(m: int) -> bool:
                rows = rows_of(m)
                M = Phi[rows]
                x = np.linalg.lstsq(M, r[rows], rcond=None)[0]
                return bool(np.abs(r[rows] - M @ x).max() <= leaf_tol)

            lo, hi = 1, S  # consistent(lo) holds: one step's rows are below rank n
            if consistent(hi):
                lo = hi
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if consistent(mid):
                    lo = mid
                else:
                    hi = mid
            rows = np.arange(Phi.shape[0])[rows_of(lo)]
            if rows.size >= n + tree.REDUNDANCY and tree.full_rank(Phi[rows], n):
                out.append(rows)
        return out

    def polish(self, e: Explanation, r: np.ndarray, tol: float) -> Explanation:
        """:meth:`_polish` with the window's count in place of the per-step one."""
        Phi = self.m.window.Phi
        rows = np.flatnonzero(e.clean)
        Q = np.linalg.qr(Phi[rows])[0]
        h = np.minimum((Q * Q).sum(axis=1), 1.0 - 1e-12)
        drop = np.abs((r[rows] - e.pred[rows]) / (1.0 - h)) > tol
        if not drop.any():
            return e
        keep = e.clean.copy()
        keep[rows[drop]] = False
        if not tree.full_rank(Phi[keep], Phi.shape[1]):
            return e
        x = np.linalg.lstsq(Phi[keep], r[keep], rcond=None)[0]
        pred = Phi @ x
        clean = np.abs(r - pred) <= tol
        if (~clean).sum() > e.total:
            return e
        return self.m._explanation(x, pred, clean)
