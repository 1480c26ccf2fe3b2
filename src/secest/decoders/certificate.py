"""The l1 optimality certificate every exact method's answer must pass.

For ``min_x ‖r − Φ x‖₁`` (equivalently the paper's ``min ‖E‖₁ s.t. Q2ᵀE = Q2ᵀr``) a dual vector
``w`` with ``Φᵀw = 0`` and ``|w| ≤ 1`` gives the lower bound ``rᵀw ≤ ‖r − Φ x‖₁`` for every ``x``.
An answer ``(x0, Ê)`` is certified optimal when it reconstructs the data (``Φ x0 + Ê = r``), some
such ``w`` exists, and the gap ``‖Ê‖₁ − rᵀw`` is zero — all to ``CERT_RTOL`` relative to the
data's scale. The same ``w`` also proves the paper's QR form optimal (``w = Q2 λ``).

:func:`certificate_figures` is the one formula (stacked over windows); :func:`certify_l1` reads
it for one window. The compiled fast path computes the same figures in
``secest.decoders._numba_witness._figures_ok`` (a compiled copy, tested equal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CERT_RTOL", "Certificate", "certify_l1", "certify_l1_many", "certificate_figures"]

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


def certificate_figures(Phi, R, X, E, W) -> np.ndarray:
    """The four relative figures for the rows of ``R, X, E, W``: shape (4, N), rows
    reconstruction, dual infeasibility, bound violation, gap (see ``CERT_RTOL``)."""
    r_inf = np.maximum(np.abs(R).max(axis=1, initial=0.0), _TINY)
    r_one = np.maximum(np.abs(R).sum(axis=1), _TINY)
    col_scale = max(float(np.abs(Phi).sum(axis=0).max(initial=0.0)), _TINY)
    reconstruction = np.abs(X @ Phi.T + E - R).max(axis=1, initial=0.0) / r_inf
    dual_inf = np.abs(W @ Phi).max(axis=1, initial=0.0) / col_scale
    bound = np.maximum(np.abs(W).max(axis=1, initial=0.0) - 1.0, 0.0)
    gap = np.abs(np.abs(E).sum(axis=1) - np.einsum("ij,ij->i", R, W)) / r_one
    return np.array([reconstruction, dual_inf, bound, gap])


def certify_l1_many(Phi, R, X, E, W, rtol: float = CERT_RTOL):
    """:func:`certificate_figures` judged against ``rtol``: ``(ok, gap)`` arrays over windows."""
    figs = certificate_figures(Phi, R, X, E, W)
    return (figs <= rtol).all(axis=0), figs[3]


def certify_l1(
    Phi: np.ndarray,
    r: np.ndarray,
    x0: np.ndarray,
    attack: np.ndarray,
    w: np.ndarray,
    rtol: float = CERT_RTOL,
) -> Certificate:
    """Check that ``(x0, attack)`` is an l1 optimum for ``r`` with the dual witness ``w``."""
    figs = certificate_figures(Phi, r[None], x0[None], attack[None], w[None])[:, 0]
    recon, dual_inf, bound, gap = (float(f) for f in figs)
    ok = bool(recon <= rtol and dual_inf <= rtol and bound <= rtol and gap <= rtol)
    return Certificate(ok, gap, dual_inf, bound, recon)
