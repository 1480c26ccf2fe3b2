"""The l1 optimality certificate every exact method's answer must pass.

For ``min_x ‖r − Φ x‖₁`` (equivalently the paper's ``min ‖E‖₁ s.t. Q2ᵀE = Q2ᵀr``) a dual vector
``w`` with ``Φᵀw = 0`` and ``|w| ≤ 1`` gives the lower bound ``rᵀw ≤ ‖r − Φ x‖₁`` for every ``x``.
An answer ``(x0, Ê)`` is certified optimal when it reconstructs the data (``Φ x0 + Ê = r``), some
such ``w`` exists, and the gap ``‖Ê‖₁ − rᵀw`` is zero — all to ``CERT_RTOL`` relative to the
data's scale. The same ``w`` also proves the paper's QR form optimal (``w = Q2 λ``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CERT_RTOL", "Certificate", "certify_l1", "basis_dual", "polish_on_basis"]

#: Relative tolerance of the certificate: reconstruction residual against ``‖r‖∞``, dual
#: infeasibility ``‖Φᵀw‖∞`` against ``max_j ‖Φ_{:,j}‖₁``, bound violation ``max|w| − 1`` against 1,
#: and the duality gap against ``‖r‖₁``.
CERT_RTOL = 1e-7

_TINY = np.finfo(float).tiny


@dataclass(frozen=True, slots=True)
class Certificate:
    """Outcome of :func:`certify_l1` (all figures relative, see ``CERT_RTOL``)."""

    ok: bool
    gap: float
    dual_infeasibility: float
    bound_violation: float
    reconstruction: float

    @property
    def message(self) -> str:
        verdict = "certified l1 optimum" if self.ok else "NOT certified"
        return (
            f"{verdict}: gap {self.gap:.1e}, dual infeasibility {self.dual_infeasibility:.1e}, "
            f"bound violation {self.bound_violation:.1e}, reconstruction {self.reconstruction:.1e} "
            f"(tolerance {CERT_RTOL:.0e})"
        )


def certify_l1(
    Phi: np.ndarray,
    r: np.ndarray,
    x0: np.ndarray,
    attack: np.ndarray,
    w: np.ndarray,
    rtol: float = CERT_RTOL,
) -> Certificate:
    """Check that ``(x0, attack)`` is an l1 optimum for ``r`` with the dual witness ``w``."""
    r_inf = max(float(np.abs(r).max(initial=0.0)), _TINY)
    r_one = max(float(np.abs(r).sum()), _TINY)
    col_scale = max(float(np.abs(Phi).sum(axis=0).max(initial=0.0)), _TINY)
    reconstruction = float(np.abs(Phi @ x0 + attack - r).max(initial=0.0)) / r_inf
    dual_inf = float(np.abs(Phi.T @ w).max(initial=0.0)) / col_scale
    bound = max(float(np.abs(w).max(initial=0.0)) - 1.0, 0.0)
    gap = abs(float(np.abs(attack).sum()) - float(r @ w)) / r_one
    ok = bool(reconstruction <= rtol and dual_inf <= rtol and bound <= rtol and gap <= rtol)
    return Certificate(ok, gap, dual_inf, bound, reconstruction)


def basis_dual(Phi: np.ndarray, residual: np.ndarray, basis: np.ndarray) -> np.ndarray | None:
    """Dual witness for a basic LAD solution: ``w_N = sign(residual_N)``, ``Φ_Bᵀ w_B = −Φ_Nᵀ w_N``.

    ``basis`` holds ``n`` row indices where the residual is zero. Returns ``None`` when ``Φ_B`` is
    singular. The solution is optimal exactly when the returned ``w`` has ``|w_B| ≤ 1``.
    """
    w = np.sign(residual)
    w[basis] = 0.0
    try:
        w[basis] = np.linalg.solve(Phi[basis].T, -(Phi.T @ w))
    except np.linalg.LinAlgError:
        return None
    return w


def polish_on_basis(Phi: np.ndarray, r: np.ndarray, basis: np.ndarray) -> np.ndarray | None:
    """``x0`` with zero residual on the ``n`` basis rows (``Φ_B x0 = r_B``), or ``None`` if
    singular."""
    try:
        return np.linalg.solve(Phi[basis], r[basis])
    except np.linalg.LinAlgError:
        return None
