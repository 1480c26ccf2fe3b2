"""The l1 decoder as least-absolute-deviation regression, solved through its dual with HiGHS.

``min_E ‖E‖₁ s.t. Q2ᵀE = Q2ᵀr`` has the same optimum as ``min_x ‖r − Φ x‖₁``, whose LP dual is
``max rᵀw s.t. Φᵀw = 0, −1 ≤ w ≤ 1``: ``n`` equality rows and ``pT`` boxed columns, which HiGHS's
dual simplex solves much faster than the paper's form. ``x0`` is read from the equality duals, then
polished on the rows it fits exactly; the primal ``w`` is the certificate's witness.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import OptimizeResult, linprog

from .base import Window, register_method
from .highs_program import HighsProgram

__all__ = ["LAD", "polish_zero_rows"]

#: A row whose residual is below this (relative to ‖r‖∞) counts as fitted exactly when polishing.
POLISH_RTOL = 1e-9


def polish_zero_rows(Phi: np.ndarray, r: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Refit ``x0`` by least squares on the rows it already fits to ``POLISH_RTOL``.

    A vertex of the LAD program fits at least ``n`` rows exactly; re-solving on them removes the
    solver's feasibility tolerance from ``x0``. Returns ``x0`` unchanged when the fitted rows do not
    determine it or the refit would raise the l1 objective.
    """
    residual = r - Phi @ x0
    scale = max(float(np.abs(r).max(initial=0.0)), np.finfo(float).tiny)
    fitted = np.abs(residual) <= POLISH_RTOL * scale
    if fitted.sum() < Phi.shape[1]:
        return x0
    sub = Phi[fitted]
    x_new, _, rank, _ = np.linalg.lstsq(sub, r[fitted], rcond=None)
    if rank < Phi.shape[1]:
        return x0
    if np.abs(r - Phi @ x_new).sum() <= np.abs(residual).sum() * (1 + 1e-12) + 1e-300:
        return x_new
    return x0


@register_method
class LAD(HighsProgram):
    """``method="lad"``: least-absolute-deviation regression via its LP dual, HiGHS."""

    name = "lad"
    path = "highs-dual"

    def __init__(self, window: Window) -> None:
        super().__init__(window)
        self._A_eq = np.ascontiguousarray(window.Phi.T)  # Φᵀ w = 0
        self._b_eq = np.zeros(window.n_states)

    def _linprog(self, r: np.ndarray) -> OptimizeResult:
        # max rᵀw  ⇔  min −rᵀw,  s.t. Φᵀw = 0, −1 ≤ w ≤ 1
        return linprog(-r, A_eq=self._A_eq, b_eq=self._b_eq, bounds=(-1, 1), method="highs")

    def _read(
        self, r: np.ndarray, res: OptimizeResult
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        Phi = self.window.Phi
        w = res.x
        x0 = polish_zero_rows(Phi, r, -res.eqlin.marginals)  # x = −(equality duals)
        return x0, r - Phi @ x0, w
