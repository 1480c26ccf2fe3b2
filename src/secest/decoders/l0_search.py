"""The l0 decoder's search at one level: leaf test, verification of the survivors, the choice.

:func:`explanations` runs a level ``q'`` of :class:`~secest.decoders.l0.L0`'s search on a window
(module notes of :mod:`secest.decoders.l0`, "The search" and "Ties and noise"): the leaf test
of the level's tree, the verification of its survivors in order (the method's ``_verify``, on
its engine), and, where Theorem 1 does not make the first explanation the only one,
:func:`decide` groups the explanations found and chooses. The method's state (its window, ``q``,
``tol``, ``theorem``) is read from ``m``; this module holds no state.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .base import Solution
from .l0_explanation import REFIT_SCHEDULE, Explanation
from .l0_tree import LEAF_FACTOR, TINY, Level, full_rank, survivors
from .result import DecodeStatus

if TYPE_CHECKING:
    from .l0 import L0

__all__ = ["explanations", "decide", "leaf_test"]

_EPS = float(np.finfo(float).eps)


#: a size group of at most this many leaves is leaf-tested in numpy alone
_SMALL = 64


def leaf_test(m: L0, rows_list: list[np.ndarray], nulls: list[np.ndarray], r: np.ndarray,
              leaf_tol: float) -> list[np.ndarray]:
    """:func:`~secest.decoders.l0_tree.survivors` (the leaves passing the leaf test, best
    first), the same arrays on either engine. On numba a compiled pass first drops the leaves
    no order of the test's sums could pass (:func:`secest.decoders._numba_l0.leaf_bound`);
    numpy's test then runs on the few left, as on all of them in numpy."""
    k = m._k
    if k is None:
        return survivors(rows_list, nulls, r, leaf_tol)
    out: list[np.ndarray] = []
    for rows, L in zip(rows_list, nulls, strict=True):
        if L.shape[1] and rows.shape[0] > _SMALL:
            maybe = np.empty(rows.shape[0], dtype=np.intp)
            maybe = maybe[: k.leaf_bound(L, rows, r, leaf_tol, 2.0 * (rows.shape[1] + 2) * _EPS,
                                         maybe)]
            rows, L = rows[maybe], L[maybe]
        out += survivors([rows], [L], r, leaf_tol)
    return out


def explanations(m: L0, level: Level, r: np.ndarray, tol: float,
                 seed: Explanation | None) -> Solution | str | None:
    """The unique sparsest explanation at this level, a NOT_UNIQUE message, or None."""
    leaf_tol = LEAF_FACTOR * tol
    cands = leaf_test(m, level.rows, level.nulls, r, leaf_tol)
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
    # noise-free (default tol) a clean leaf's x is exact: no loose first cuts needed
    schedule = REFIT_SCHEDULE if m.tol is not None else (1.0,)
    found: list[Explanation] = []
    alive = [np.ones(c.shape[0], dtype=bool) for c in cands]

    def cover(e: Explanation) -> None:
        # a leaf whose rows e fits gives e again (up to the tolerance): skip it
        for c, a in zip(cands, alive, strict=True):
            a &= ~(np.abs(r[c] - e.pred[c]).max(axis=1) <= tol)

    if seed is not None:
        if m.theorem is not None:
            return m._single(seed, r, tol, f"l0-level{level.q}", "the guessed x0")
        found.append(seed)
        cover(seed)
    for c, a in zip(cands, alive, strict=True):
        while (e := m._verify(c, a, r, tol, schedule, level.q)) is not None:
            if m.theorem is not None:
                return m._single(e, r, tol, f"l0-level{level.q}", f"level {level.q}")
            found.append(e)
            cover(e)
    if not found:
        return None
    return decide(m, found, r, tol, level.q)


def decide(m: L0, found: list[Explanation], r: np.ndarray, tol: float,
           q: int) -> Solution | str:
    """Group the explanations (same = their common clean rows determine x0) and choose."""
    Phi = m.window.Phi
    n = Phi.shape[1]
    found = sorted(found, key=lambda e: e.total)
    groups: list[tuple[np.ndarray, list[Explanation]]] = []  # (common clean rows, members)
    for e in found:
        for g, (common, members) in enumerate(groups):
            both = common & e.clean
            if full_rank(Phi[both], n):
                groups[g] = (both, members + [e])
                break
        else:
            groups.append((e.clean.copy(), [e]))
    best = found[0]
    ties = [g for g in groups if g[1][0].total == best.total]
    if len(ties) > 1:
        return (
            f"{len(ties)} distinct explanations with {best.total} attacked entries (at most "
            f"{q} per step) fit the window: x0 is not identifiable"
        )
    common, members = groups[0]
    others = len(groups) - 1
    x, pred = best.x, best.pred
    note = ""
    if len(members) > 1:
        # members differ only along directions their common clean rows hardly see: the
        # least-squares fit on those rows is the estimate none of them biases
        x_c = np.linalg.lstsq(Phi[common], r[common], rcond=None)[0]
        pred_c = Phi @ x_c
        bad = ~(np.abs(r - pred_c) <= 2 * tol)
        if np.add.reduceat(bad.astype(np.intp), m._starts).max(initial=0) <= q:
            x, pred = x_c, pred_c
            sv = np.linalg.svd(Phi[common], compute_uv=False)
            spread = 2 * tol * math.sqrt(int(common.sum())) / max(float(sv[-1]), TINY)
            note = (
                f"; {len(members)} explanations agree up to the tolerance: x0 is the least-"
                f"squares fit on the {int(common.sum())} rows all of them call clean, "
                f"determined to ±{spread:.3g} (2·tol·√rows/σ_min)"
            )
    msg = (
        f"unique sparsest explanation: {best.total} attacked entries, at most {q} per "
        f"step (residual tolerance {tol:.3g}"
        + note
        + (f"; {others} less sparse explanation(s) also fit" if others else "")
        + ")"
    )
    return Solution(
        x0=x, status=DecodeStatus.OPTIMAL, message=msg, path=f"l0-level{q}",
        attack=r - pred,
    )
