"""Exact sparsest (l0) decoding for attack sets that change every step.

``method="l0"`` finds every ``x0`` that explains the window with at most ``q`` inconsistent
sensors per step, by enumerating candidate clean rows at a few steps, and reports the sparsest
explanation only when it is unique. Unlike the l1 program it keeps Theorem 1's guarantee at the
bound ``q = ⌈p/2 − 1⌉`` (and against adversaries that defeat l1 there).

The search
----------
At every step ``k`` with ``m_k`` observed sensors at least ``m_k − q`` are clean. Pick steps
``k1, k2, …`` (greedily, for conditioning) and at each one a subset of ``m_k − q`` of its rows;
a *leaf* is a combination of such subsets whose stacked rows ``Φ_S`` have rank ``n`` and at least
``REDUNDANCY`` more rows than ``n``. Every valid ``x0`` is consistent with all rows of at least
one leaf, and a leaf's rows determine it, so evaluating every leaf finds **all** valid ``x0``:
exhaustive, hence uniqueness is decided, not guessed.

The tree of leaves depends only on the window's shape, so it is built once per ``Window`` and
level (for ``n = 10, p = 5, q = 2``: 10⁴ leaves of 12 rows). Per window the work is:

1. *leaf test*: ``‖L_S r_S‖∞ ≤ LEAF_FACTOR · tol`` with ``L_S`` an orthonormal basis of the left
   null space of ``Φ_S`` (precomputed) — one batched matrix–vector product; a leaf holding an
   attacked row fails it unless the attack happens to be consistent with the others;
2. *verification* of the few survivors against the whole window: ``x = Φ_S⁺ r_S``, residuals of
   all rows, refit by least squares on the rows within ``tol``, count inconsistent rows per step;
3. the survivors whose every step has at most ``q`` inconsistent rows are the explanations; two
   explanations are the same when their predicted outputs agree within ``2·tol`` on every row.

Levels ``q' = 0, 1, …, q`` are tried in turn and the first level with an explanation is used
(cheap levels first; by Theorem 1 no sparser spurious explanation exists inside the bound). The
answer is the explanation with the fewest inconsistent rows at that level (the sparsest
explanation, lexicographically: per-step maximum, then total); when two distinct explanations
tie, the status is ``NOT_UNIQUE`` and ``x0`` is NaN.

Thresholds
----------
``tol`` (option, absolute) is the residual below which a row counts as consistent; default
``L0_RTOL · ‖r‖∞`` (noise-free data). With measurement noise of standard deviation ``σ`` pass
``tol ≈ 4σ`` (and ``attack_tol=tol`` to ``SecureDecoder`` so ``attacked`` uses the same cut). The
leaf test uses ``LEAF_FACTOR · tol`` because ``L_S r_S`` sums several noisy rows.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from .._validation import InputError, as_int
from .base import Method, Solution, Window, register_method
from .result import DecodeStatus

__all__ = ["L0", "L0_RTOL", "LEAF_FACTOR", "REDUNDANCY", "MAX_LEAVES", "RANK_RTOL"]

#: Default consistency threshold relative to the window's ``‖r‖∞`` (noise-free data).
L0_RTOL = 1e-6
#: Leaf test threshold, in multiples of ``tol``.
LEAF_FACTOR = 4.0
#: Extra rows (beyond ``n``) every leaf carries, so the leaf test can reject attacked rows.
REDUNDANCY = 2
#: Default budget: a level whose tree would need more leaves than this is not searched.
MAX_LEAVES = 200_000
#: A stacked ``Φ_S`` counts as rank ``n`` when ``σ_min / σ_max > RANK_RTOL``.
RANK_RTOL = 1e-9
_TINY = np.finfo(float).tiny


class _Budget(Exception):
    """The tree of a level needs more leaves than ``max_leaves``."""


class _Level:
    """The precomputed leaves of one level ``q'`` (data-independent)."""

    def __init__(self, Phi: np.ndarray, groups: list[np.ndarray], order: list[int], q: int,
                 max_leaves: int) -> None:
        n = Phi.shape[1]
        self.q = q
        # leaves grouped by size s: rows (N, s) and left-null bases L (N, s - n, s)
        self.rows: list[np.ndarray] = []
        self.nulls: list[np.ndarray] = []
        # branches that never reach rank n: their rows and left-null bases (if any redundancy)
        self.deficient_rows: list[np.ndarray] = []
        self.deficient_nulls: list[np.ndarray] = []
        self.n_leaves = 0
        open_ = np.zeros((1, 0), dtype=np.intp)
        for k in order:
            rows_k = groups[k]
            s = rows_k.size - q
            if s <= 0:
                continue
            subsets = np.array(list(itertools.combinations(rows_k, s)), dtype=np.intp)
            total = open_.shape[0] * subsets.shape[0]
            if self.n_leaves + total > max_leaves:
                raise _Budget(self.n_leaves + total)
            new = np.concatenate(
                [np.repeat(open_, subsets.shape[0], axis=0), np.tile(subsets, (open_.shape[0], 1))],
                axis=1,
            )
            done, U = _rank_and_basis(Phi, new, n)
            if done.any():
                self.rows.append(new[done])
                self.nulls.append(U[done])
                self.n_leaves += int(done.sum())
            open_ = new[~done]
            if open_.shape[0] == 0:
                break
        self.deficient_ranks = np.zeros(0, dtype=int)
        if open_.shape[0]:
            # the window ran out of steps: full-rank branches become leaves with what redundancy
            # they have; the others never determine x0 (each consistent one is a continuum)
            size = open_.shape[1]
            U, sv, _ = np.linalg.svd(Phi[open_], full_matrices=True)
            rank = (sv > RANK_RTOL * np.maximum(sv[:, :1], _TINY)).sum(axis=1)
            full = rank == n
            if full.any():
                self.rows.append(open_[full])
                self.nulls.append(np.ascontiguousarray(np.swapaxes(U[full][:, :, n:], 1, 2)))
                self.n_leaves += int(full.sum())
            if (~full).any():
                r_max = int(rank[~full].max())
                self.deficient_rows.append(open_[~full])
                self.deficient_nulls.append(
                    np.ascontiguousarray(np.swapaxes(U[~full][:, :, r_max:size], 1, 2))
                )
                self.deficient_ranks = rank[~full]


def _rank_and_basis(Phi: np.ndarray, rows: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Which stacks ``Φ[rows]`` are leaves (rank n, ``REDUNDANCY`` spare rows), and their L."""
    s = rows.shape[1]
    if s < n + REDUNDANCY:
        return np.zeros(rows.shape[0], dtype=bool), np.zeros((rows.shape[0], 0, s))
    mats = Phi[rows]  # (N, s, n)
    U, sv, _ = np.linalg.svd(mats, full_matrices=True)
    done = sv[:, -1] > RANK_RTOL * np.maximum(sv[:, 0], _TINY)
    L = np.swapaxes(U[:, :, n:], 1, 2)  # (N, s - n, s): L Φ_S = 0, orthonormal rows
    return done, np.ascontiguousarray(L)


def _step_order(Phi: np.ndarray, groups: list[np.ndarray], n: int) -> list[int]:
    """Steps in greedy order of how much they add to the row-normalised stack's conditioning.

    Each pick maximises ``log det(G + εI)`` of the Gram matrix of the chosen steps' unit rows; the
    remaining steps follow in time order (only rank-deficient branches reach them).
    """
    norms = np.linalg.norm(Phi, axis=1)
    unit = Phi / np.maximum(norms, _TINY)[:, None]
    candidates = [k for k, g in enumerate(groups) if g.size]
    order: list[int] = []
    G = np.zeros((n, n))
    eps = 1e-6
    for _ in range(min(len(candidates), 2 * n)):
        best, best_val = None, -np.inf
        for k in candidates:
            if k in order:
                continue
            B = unit[groups[k]]
            val = np.linalg.slogdet(G + B.T @ B + eps * np.eye(n))[1]
            if val > best_val + 1e-12:
                best, best_val = k, val
        if best is None:
            break
        order.append(best)
        B = unit[groups[best]]
        G = G + B.T @ B
    order += [k for k in candidates if k not in order]
    return order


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

    Statuses: ``OPTIMAL`` (the sparsest explanation is unique), ``NOT_UNIQUE`` (two distinct
    explanations tie, or a branch leaves ``x0`` undetermined), ``SOLVER_FAILED`` (no explanation
    with at most ``q`` attacked sensors per step, or the search budget was exceeded).
    """

    name = "l0"
    options = ("q", "tol", "max_leaves")

    def __init__(self, window: Window, q: object = None, tol: object = None,
                 max_leaves: object = MAX_LEAVES) -> None:
        super().__init__(window)
        p = window.n_sensors
        if q is None:
            q = math.ceil(p / 2 - 1)
        self.q = as_int("q", q, low=0, high=p - 1)
        if tol is not None:
            try:
                tol = float(tol)  # type: ignore[arg-type]
            except (TypeError, ValueError) as err:
                raise InputError(f"tol must be a number >= 0; got {tol!r}") from err
            if not np.isfinite(tol) or tol < 0:
                raise InputError(f"tol must be a finite number >= 0; got {tol!r}")
        self.tol = tol
        self.max_leaves = as_int("max_leaves", max_leaves, low=1)
        steps = window.steps
        self._steps = steps
        self._groups = [np.flatnonzero(steps == k) for k in range(window.horizon)]
        # reduceat boundaries: rows are sorted by index, hence by step
        present = [k for k in range(window.horizon) if self._groups[k].size]
        self._starts = np.array([self._groups[k][0] for k in present], dtype=np.intp)
        self._order = _step_order(window.Phi, self._groups, window.n_states)
        self._levels: dict[int, _Level | int] = {}

    def _level(self, q: int) -> _Level | int:
        """The tree of level ``q``, built on first use; an int (leaves needed) if over budget."""
        if q not in self._levels:
            try:
                self._levels[q] = _Level(
                    self.window.Phi, self._groups, self._order, q, self.max_leaves
                )
            except _Budget as over:
                self._levels[q] = int(over.args[0])
        return self._levels[q]

    # -- per window ---------------------------------------------------------------------------
    def solve(self, r: np.ndarray) -> Solution:
        n = self.window.n_states
        tol = self.tol
        if tol is None:
            tol = L0_RTOL * max(float(np.abs(r).max(initial=0.0)), _TINY)
        skipped = []
        for q in range(self.q + 1):
            level = self._level(q)
            if isinstance(level, int):
                skipped.append((q, level))
                continue
            found = self._explanations(level, r, tol)
            if found is None:
                continue
            if isinstance(found, str):
                return _failed(n, r, DecodeStatus.NOT_UNIQUE, found)
            return found
        if skipped:
            q, need = skipped[0]
            return _failed(
                n, r, DecodeStatus.SOLVER_FAILED,
                f"no explanation with at most {q - 1} attacked sensors per step, and level q={q} "
                f"needs {need} candidates > max_leaves={self.max_leaves}",
            )
        return _failed(
            n, r, DecodeStatus.SOLVER_FAILED,
            f"no x0 explains the window with at most q={self.q} attacked sensors per step "
            f"(residual tolerance {tol:.3g})",
        )

    def _explanations(self, level: _Level, r: np.ndarray, tol: float) -> Solution | str | None:
        """The unique sparsest explanation at this level, a NOT_UNIQUE message, or None."""
        Phi = self.window.Phi
        leaf_tol = LEAF_FACTOR * tol
        cand_rows: list[np.ndarray] = []
        for rows, L in zip(level.rows, level.nulls, strict=True):
            z = np.matmul(L, r[rows][:, :, None])[:, :, 0]  # L_S r_S, zero for a clean leaf
            ok = np.abs(z).max(axis=1) <= leaf_tol
            cand_rows.extend(rows[ok])
        for rows, L, in zip(level.deficient_rows, level.deficient_nulls, strict=True):
            if L.shape[1]:
                z = np.matmul(L, r[rows][:, :, None])[:, :, 0]
                ok = np.abs(z).max(axis=1) <= leaf_tol
            else:
                ok = np.ones(rows.shape[0], dtype=bool)
            if ok.any():
                return (
                    f"{int(ok.sum())} candidate clean set(s) with at most {level.q} attacked "
                    "sensors per step leave x0 undetermined (rank < n_states over the window)"
                )
        if not cand_rows:
            return None
        explanations: list[tuple[int, np.ndarray, np.ndarray]] = []  # (total, x0, predicted)
        for rows in cand_rows:
            # a leaf determines x0: if a known explanation fits its rows, it is that one
            if any(np.abs(r[rows] - pred[rows]).max() <= tol for _, _, pred in explanations):
                continue
            x = np.linalg.lstsq(Phi[rows], r[rows], rcond=None)[0]
            good = None
            for _ in range(3):  # refit on the consistent rows until the set settles
                consistent = np.abs(r - Phi @ x) <= tol
                if good is not None and np.array_equal(consistent, good):
                    break
                good = consistent
                if good.sum() < Phi.shape[1]:
                    break
                x_new, _, rank, _ = np.linalg.lstsq(Phi[good], r[good], rcond=None)
                if rank < Phi.shape[1]:
                    break
                x = x_new
            bad = ~(np.abs(r - Phi @ x) <= tol)
            per_step = np.add.reduceat(bad.astype(np.intp), self._starts)
            if per_step.max(initial=0) > level.q:
                continue
            pred = Phi @ x
            if any(np.abs(pred - other).max() <= 2 * tol for _, _, other in explanations):
                continue
            explanations.append((int(bad.sum()), x, pred))
        if not explanations:
            return None
        explanations.sort(key=lambda e: e[0])
        best = explanations[0]
        if len(explanations) > 1 and explanations[1][0] == best[0]:
            ties = sum(1 for e in explanations if e[0] == best[0])
            return (
                f"{ties} distinct explanations with {best[0]} attacked entries (at most "
                f"{level.q} per step) fit the window: x0 is not identifiable"
            )
        others = len(explanations) - 1
        msg = (
            f"unique sparsest explanation: {best[0]} attacked entries, at most {level.q} per "
            f"step (residual tolerance {tol:.3g}"
            + (f"; {others} less sparse explanation(s) also fit" if others else "")
            + ")"
        )
        return Solution(
            x0=best[1], status=DecodeStatus.OPTIMAL, message=msg, path=f"l0-level{level.q}",
            attack=r - Phi @ best[1],
        )


def _failed(n: int, r: np.ndarray, status: DecodeStatus, message: str) -> Solution:
    return Solution(
        x0=np.full(n, np.nan), status=status, message=message, path="l0", attack=np.zeros(r.size)
    )
