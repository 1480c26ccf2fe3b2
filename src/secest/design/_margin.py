"""The support-margin problem of the secure design (``objective="margin"``), for SLSQP.

Maximise ``t`` with every normalised entry ``|(C v_i)_j| / ‖C v_i‖ ≥ t`` (an epigraph form),
within the cost and gain budgets and with the poles kept apart.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FAIL", "MarginConstraints", "fill_budget_rows"]

FAIL = -1e3  # value of every constraint where the eigenvector matrix is singular


def fill_budget_rows(ev, vals, jac, row, lqr, cost_budget, gain_budget, min_sep, *,
                     shrink=0.0, cols=slice(None)):
    """Fill the rows both design problems share, from ``row`` on: the cost budget, the gain
    budget (if any) and the pole separations; non-finite rows are set to :data:`FAIL`.

    ``shrink`` tightens the budgets (``budget · (1 − shrink)``); ``cols`` are the Jacobian's
    columns of the pole and coefficient variables (the margin problem has one more, ``t``).
    """
    # cost_budget − J / J_lqr ≥ 0
    vals[row] = cost_budget * (1 - shrink) - ev["cost"] / lqr.cost
    jac[row, cols] = -ev["d_cost"] / lqr.cost
    row += 1
    if gain_budget is not None:
        # gain_budget − ‖G‖₂ / ‖G_lqr‖₂ ≥ 0
        vals[row] = gain_budget * (1 - shrink) - ev["gain_norm"] / lqr.gain_norm
        jac[row, cols] = -ev["d_gain"] / lqr.gain_norm
        row += 1
    # λ_{i+1} − λ_i − min_separation ≥ 0
    vals[row:] = np.diff(ev["poles"]) - min_sep
    idx = np.arange(ev["poles"].size - 1)
    jac[row + idx, idx] = -1.0
    jac[row + idx, idx + 1] = 1.0
    bad = ~np.isfinite(vals) | ~np.isfinite(jac).all(axis=1)
    vals[bad], jac[bad] = FAIL, 0.0


class MarginConstraints:
    """SLSQP inequality constraints ``g(z) ≥ 0`` of the epigraph problem, with their Jacobian.

    ``z = [δ (n), a (n (m − 1)), t]``; rows: every normalised entry minus ``t`` (mode-major),
    the cost budget, the gain budget (if any), the pole separations. One evaluation is cached
    so that SLSQP's value and Jacobian calls at the same point share it.
    """

    FAIL = FAIL

    def __init__(self, es, ref_lqr, cost_budget, gain_budget, min_separation):
        self.es, self.lqr = es, ref_lqr
        self.cost_budget, self.gain_budget, self.min_sep = cost_budget, gain_budget, min_separation
        n, m, p = es.n, es.m, es.C.shape[0]
        self.n, self.m, self.p = n, m, p
        self.n_rows = n * p + 1 + (gain_budget is not None) + (n - 1)
        self._key: bytes | None = None
        self._cache: tuple[np.ndarray, np.ndarray] | None = None

    def _compute(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = z.tobytes()
        if key == self._key and self._cache is not None:
            return self._cache
        n, m, p = self.n, self.m, self.p
        width = z.size
        try:
            with np.errstate(all="ignore"):
                ev = self.es.evaluate(z[:-1], jac=True)
        except np.linalg.LinAlgError:
            ev = None
        if ev is None:
            vals, jac = np.full(self.n_rows, self.FAIL), np.zeros((self.n_rows, width))
        else:
            vals = np.empty(self.n_rows)
            jac = np.zeros((self.n_rows, width))
            # entries of mode i minus t: rows i p … i p + p − 1
            vals[: n * p] = ev["entries"].ravel() - z[-1]
            for i in range(n):
                rows = slice(i * p, (i + 1) * p)
                jac[rows, i] = ev["d_entries"][i, :, 0]
                jac[rows, n + i * (m - 1) : n + (i + 1) * (m - 1)] = ev["d_entries"][i, :, 1:]
            jac[: n * p, -1] = -1.0
            fill_budget_rows(ev, vals, jac, n * p, self.lqr, self.cost_budget, self.gain_budget,
                             self.min_sep, cols=slice(0, -1))
        self._key, self._cache = key, (vals, jac)
        return vals, jac

    def values(self, z: np.ndarray) -> np.ndarray:
        return self._compute(z)[0]

    def cost_ratio(self, z: np.ndarray) -> float:
        """``J / J_lqr`` (from the cost row: ``cost_budget − J/J_lqr``)."""
        return float(self.cost_budget - self._compute(z)[0][self.n * self.p])

    def cost_ratio_grad(self, z: np.ndarray) -> np.ndarray:
        return -self._compute(z)[1][self.n * self.p]

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        return self._compute(z)[1]
