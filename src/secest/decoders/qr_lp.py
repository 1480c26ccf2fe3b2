"""The paper's decoder, exactly: QR of Φ, then ``min ‖E‖₁ s.t. Q2ᵀE = Q2ᵀY`` with HiGHS.

This is the reference implementation every faster path is tested against. The program is
written as an LP over ``E = E⁺ − E⁻`` (``2pT`` non-negative unknowns, ``pT − n`` equalities);
``x0 = R1⁻¹ Q1ᵀ (Y − Ê)``. The equality duals ``λ`` give the certificate's witness ``w = Q2 λ``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import qr, solve_triangular
from scipy.optimize import linprog

from .base import Guess, Method, Solution, Window, register_method, solver_failed
from .certificate import certify_l1
from .result import DecodeStatus

__all__ = ["QRLP"]


@register_method
class QRLP(Method):
    """``method="qr-lp"``: the paper's QR + l1 program, solved by scipy's HiGHS."""

    name = "qr-lp"
    exact_l1 = True
    rescale_beyond = 16  # HiGHS's feasibility tolerances are absolute (1e-7)

    def __init__(self, window: Window) -> None:
        super().__init__(window)
        Phi = window.Phi
        rows, n = Phi.shape
        Q, R = qr(Phi, mode="full")  # Φ = [Q1 Q2] [R1; 0]
        self._Q1, self._Q2, self._R1 = Q[:, :n], Q[:, n:], R[:n]
        Q2t = self._Q2.T
        self._A_eq = np.hstack([Q2t, -Q2t])  # Q2ᵀ (E⁺ − E⁻) = Q2ᵀ Y
        self._c = np.ones(2 * rows)  # ‖E‖₁ = 1ᵀ(E⁺ + E⁻)

    def solve(self, r: np.ndarray, guess: Guess | None = None) -> Solution:
        rows = r.size
        b = self._Q2.T @ r  # Ỹ = Q2ᵀ Y
        res = linprog(self._c, A_eq=self._A_eq, b_eq=b, bounds=(0, None), method="highs")
        if res.status != 0 or res.x is None:
            message = f"HiGHS status {res.status}: {res.message}"
            return solver_failed(self.window, rows, message, "highs-qr")
        E = res.x[:rows] - res.x[rows:]
        x0 = solve_triangular(self._R1, self._Q1.T @ (r - E))  # x0 = R1⁻¹ Q1ᵀ (Y − Ê)
        w = self._Q2 @ res.eqlin.marginals  # dual witness: Φᵀw = 0 since Q2 ⟂ range(Φ)
        cert = certify_l1(self.window.Phi, r, x0, E, w)
        return Solution(
            x0=x0,
            status=DecodeStatus.OPTIMAL if cert.ok else DecodeStatus.UNCERTIFIED,
            message=cert.message,
            path="highs-qr",
            attack=E,
            gap=cert.gap,
        )
