"""The paper's decoder, exactly: QR of Φ, then ``min ‖E‖₁ s.t. Q2ᵀE = Q2ᵀY`` with HiGHS.

This is the reference implementation every faster path is tested against. The program is
written as an LP over ``E = E⁺ − E⁻`` (``2pT`` non-negative unknowns, ``pT − n`` equalities);
``x0 = R1⁻¹ Q1ᵀ (Y − Ê)``. The equality duals ``λ`` give the certificate's witness ``w = Q2 λ``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import qr, solve_triangular
from scipy.optimize import OptimizeResult, linprog

from .base import Window, register_method
from .highs_program import HighsProgram

__all__ = ["QRLP"]


@register_method
class QRLP(HighsProgram):
    """``method="qr-lp"``: the paper's QR + l1 program, solved by scipy's HiGHS."""

    name = "qr-lp"
    path = "highs-qr"

    def __init__(self, window: Window) -> None:
        super().__init__(window)
        Phi = window.Phi
        rows, n = Phi.shape
        Q, R = qr(Phi, mode="full")  # Φ = [Q1 Q2] [R1; 0]
        self._Q1, self._Q2, self._R1 = Q[:, :n], Q[:, n:], R[:n]
        Q2t = self._Q2.T
        self._A_eq = np.hstack([Q2t, -Q2t])  # Q2ᵀ (E⁺ − E⁻) = Q2ᵀ Y
        self._c = np.ones(2 * rows)  # ‖E‖₁ = 1ᵀ(E⁺ + E⁻)

    def _linprog(self, r: np.ndarray) -> OptimizeResult:
        b = self._Q2.T @ r  # Ỹ = Q2ᵀ Y
        return linprog(self._c, A_eq=self._A_eq, b_eq=b, bounds=(0, None), method="highs")

    def _read(
        self, r: np.ndarray, res: OptimizeResult
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rows = r.size
        E = res.x[:rows] - res.x[rows:]
        x0 = solve_triangular(self._R1, self._Q1.T @ (r - E))  # x0 = R1⁻¹ Q1ᵀ (Y − Ê)
        w = self._Q2 @ res.eqlin.marginals  # dual witness: Φᵀw = 0 since Q2 ⟂ range(Φ)
        return x0, E, w
