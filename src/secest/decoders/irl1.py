"""Iteratively reweighted l1 (Candès, Wakin & Boyd 2008) for the decoding program.

Each iteration solves a weighted LAD problem ``min_x Σ_j w_j |r_j − φ_j x|`` through its LP dual
(``max rᵀu s.t. Φᵀu = 0, |u_j| ≤ w_j``, HiGHS), then sets ``w_j = 1 / (|ê_j| + ε_t)`` so
rows that look attacked cost less and rows that look clean cost more.

Schedule (fixed, documented)
----------------------------
- iteration 0: ``w_j = 1`` — plain l1, the ``lad`` answer (starting from row-normalised l1
  instead did worse on some systems: it failed windows plain l1 answers);
- ``ε_0 = mean_j |ê_j|`` of the iteration-0 answer, then ``ε_{t+1} = ε_t / 10``, floored at
  ``EPS_FLOOR · ‖r‖∞``;
- weights are rescaled to a largest value of 1 and floored at ``W_FLOOR`` (= 1e-6) before each LP;
- stop with ``CONVERGED`` when the set of rows fitted exactly (to ``FIT_RTOL · ‖r‖∞``) and ``x``
  (to ``X_RTOL`` relative) stop changing; ``MAX_ITER`` after ``max_iter`` LPs (default 8).

The answer is polished on the rows it fits exactly (as for ``lad``). It is a heuristic: no
optimality claim is made, and it is *not* the l1 optimum (``exact_l1 = False``).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from .._validation import as_int
from .base import Guess, Method, Solution, Window, register_method, solver_failed
from .lad import polish_zero_rows
from .result import DecodeStatus

__all__ = ["IRL1", "EPS_FLOOR", "FIT_RTOL", "X_RTOL", "MAX_ITER", "W_FLOOR"]

EPS_FLOOR = 1e-9
FIT_RTOL = 1e-9
X_RTOL = 1e-9
MAX_ITER = 8
#: Smallest weight relative to the largest passed to the LP.
W_FLOOR = 1e-6
_TINY = np.finfo(float).tiny


@register_method
class IRL1(Method):
    """``method="irl1"``: iteratively reweighted l1 with the schedule in the module docstring.

    Options
    -------
    max_iter : int
        Most weighted LPs per window (default ``MAX_ITER`` = 8).
    """

    name = "irl1"
    options = ("max_iter",)

    def __init__(self, window: Window, max_iter: object = MAX_ITER) -> None:
        super().__init__(window)
        self.max_iter = as_int("max_iter", max_iter, low=1)
        self._A_eq = np.ascontiguousarray(window.Phi.T)
        self._b_eq = np.zeros(window.n_states)

    def _weighted_lad(self, r: np.ndarray, w: np.ndarray) -> np.ndarray | None:
        # max rᵀu s.t. Φᵀu = 0, −w ≤ u ≤ w; x = −(equality duals)
        bounds = np.column_stack([-w, w])
        res = linprog(-r, A_eq=self._A_eq, b_eq=self._b_eq, bounds=bounds, method="highs")
        if res.status != 0 or res.x is None:
            return None
        return -res.eqlin.marginals

    def solve(self, r: np.ndarray, guess: Guess | None = None) -> Solution:
        Phi = self.window.Phi
        scale = max(float(np.abs(r).max(initial=0.0)), _TINY)
        w = np.ones_like(r)  # iteration 0: plain l1
        eps = None
        x_prev, fitted_prev = None, None
        for it in range(1, self.max_iter + 1):
            # rescaled weights (same minimiser), the spread capped at 1/W_FLOOR: HiGHS fails on
            # boxes of wildly different widths
            x = self._weighted_lad(r, np.maximum(w / w.max(), W_FLOOR))
            if x is None and x_prev is not None:
                return Solution(
                    x0=x_prev, status=DecodeStatus.MAX_ITER, path="irl1",
                    message=f"HiGHS found no optimum of the weighted LP at iteration {it}; "
                    "returning the previous iterate",
                )
            if x is None:
                return solver_failed(
                    self.window, r.size,
                    f"HiGHS found no optimum of the weighted LP at iteration {it}", "irl1",
                )
            x = polish_zero_rows(Phi, r, x)
            e = np.abs(r - Phi @ x)
            fitted = e <= FIT_RTOL * scale
            if x_prev is not None and np.array_equal(fitted, fitted_prev):
                if np.abs(x - x_prev).max() <= X_RTOL * max(np.abs(x).max(), _TINY):
                    return Solution(
                        x0=x, status=DecodeStatus.CONVERGED, path="irl1",
                        message=f"converged after {it} weighted LPs ({int(fitted.sum())} rows "
                        "fitted exactly)",
                    )
            if eps is None:
                eps = float(np.mean(e))
            else:
                eps = eps / 10.0
            eps = max(eps, EPS_FLOOR * scale)
            w = 1.0 / (e + eps)  # w_j = 1 / (|ê_j| + ε_t)
            x_prev, fitted_prev = x, fitted
        return Solution(
            x0=x, status=DecodeStatus.MAX_ITER, path="irl1",
            message=f"stopped after max_iter={self.max_iter} weighted LPs without settling",
        )
