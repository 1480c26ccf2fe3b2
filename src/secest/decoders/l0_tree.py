"""The l0 decoder's search tree: the precomputed leaves of a level and the leaf test.

A level ``q'`` keeps, for every choice of ``rows − q'`` clean rows per step along a greedy step
order (:func:`step_order`), the stacks that reach rank ``n`` with ``REDUNDANCY`` spare rows and
their orthonormal left-null bases ``L`` (``L Φ_S = 0``); a window's survivors are the leaves with
``‖L_S r_S‖∞`` within the leaf tolerance (:func:`survivors`). Data-independent: built once per
window shape by :class:`secest.decoders.l0.L0` (and :mod:`secest.decoders.l0_budget`).
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = [
    "LEAF_FACTOR", "REDUNDANCY", "COMBO_CHUNK", "MAX_LEAVES", "RANK_RTOL", "TINY",
    "BudgetExceeded", "Level", "full_rank", "full_rank_sv", "step_order", "survivors",
]

#: Leaf test threshold, in multiples of ``tol``.
LEAF_FACTOR = 4.0
#: Extra rows (beyond ``n``) every leaf carries, so the leaf test can reject attacked rows.
REDUNDANCY = 2
#: Whole-step leaves tested at once in the budget search (it stops at the first chunk that
#: holds an explanation).
COMBO_CHUNK = 512
#: Default budget: a level whose tree would need more leaves than this is not searched.
MAX_LEAVES = 200_000
#: A stacked ``Φ_S`` counts as rank ``n`` when ``σ_min / σ_max > RANK_RTOL``.
RANK_RTOL = 1e-9
TINY = np.finfo(float).tiny


class BudgetExceeded(Exception):
    """The tree of a level needs more leaves than ``max_leaves``."""


class Level:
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
                raise BudgetExceeded(self.n_leaves + total)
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
            rank = (sv > RANK_RTOL * np.maximum(sv[:, :1], TINY)).sum(axis=1)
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
    done = full_rank_sv(sv)
    L = np.swapaxes(U[:, :, n:], 1, 2)  # (N, s - n, s): L Φ_S = 0, orthonormal rows
    return done, np.ascontiguousarray(L)


def step_order(Phi: np.ndarray, groups: list[np.ndarray], n: int) -> list[int]:
    """Steps in greedy order of how much they add to the row-normalised stack's conditioning.

    Each pick maximises ``log det(G + εI)`` of the Gram matrix of the chosen steps' unit rows; the
    remaining steps follow in time order (only rank-deficient branches reach them).
    """
    norms = np.linalg.norm(Phi, axis=1)
    unit = Phi / np.maximum(norms, TINY)[:, None]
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


def survivors(rows_list: list[np.ndarray], nulls: list[np.ndarray], r: np.ndarray,
               leaf_tol: float) -> list[np.ndarray]:
    """Leaves passing ``‖L_S r_S‖∞ ≤ leaf_tol``, per leaf size, best first."""
    out: list[np.ndarray] = []
    for rows, L in zip(rows_list, nulls, strict=True):
        if L.shape[1]:
            z = np.abs(np.matmul(L, r[rows][:, :, None])[:, :, 0]).max(axis=1)
        else:  # a leaf of exactly n rows (the window ran out of steps): no test, verify it
            z = np.zeros(rows.shape[0])
        ok = np.flatnonzero(z <= leaf_tol)
        if ok.size:
            out.append(rows[ok[np.argsort(z[ok], kind="stable")]])
    return out


def full_rank_sv(sv: np.ndarray) -> np.ndarray:
    """Which of a stack's matrices, by their singular values ``sv`` (N, k; descending), have
    rank k: ``σ_min / σ_max > RANK_RTOL`` (:func:`full_rank`'s test, batched)."""
    return sv[:, -1] > RANK_RTOL * np.maximum(sv[:, 0], TINY)


def full_rank(M: np.ndarray, n: int) -> bool:
    if M.shape[0] < n:
        return False
    sv = np.linalg.svd(M, compute_uv=False)
    return bool(sv[-1] > RANK_RTOL * max(float(sv[0]), TINY))
