"""Eigenstructure assignment with real poles, parametrised smoothly and differentiated.

``Eigenstructure`` maps the design parameters (pole shifts and null-space coefficients) to the
gain ``G = W V⁻¹``, its closed-loop eigenvectors, the support entries, the quadratic cost and
``‖G‖₂``, with analytic derivatives; ``start_coefficients`` gives the start from ``place``.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg as sla
import scipy.signal as ssig

__all__ = ["Eigenstructure", "start_coefficients"]


class Eigenstructure:
    """Parametrised eigenstructure assignment around fixed reference poles, with derivatives.

    For a pole ``λ`` the pairs ``(v, w)`` with ``(A − λI) v + B w = 0`` form the null space of
    ``M(λ) = [A − λI, B]`` (dimension ``m`` for a controllable pair). Any ``n`` such pairs with
    linearly independent ``v_i`` give ``G = W V⁻¹``, for which ``(A + BG) v_i = λ_i v_i``; ``G``
    does not depend on the scale of each pair. The basis of each null space is made smooth in
    the pole shift ``δ`` by fixing its projection on the reference basis ``N0``:
    ``[M(λ); N0ᵀ] N(λ) = [0; I]``. The coefficient ``c_i`` lives on the affine plane
    ``c0_i + U_i a_i`` (``U_i`` spans ``c0_i``'s complement), which removes the scale.

    The parameter vector is ``z = [δ (n), a (n (m − 1))]``.
    """

    def __init__(self, A, B, C, Q, R, ref, c0):
        self.A, self.B, self.C, self.Q, self.R = A, B, C, Q, R
        self.n, self.m = B.shape
        self.ref = ref
        n, m = self.n, self.m
        self.N0 = np.stack(
            [sla.null_space(np.hstack([A - lam * np.eye(n), B])) for lam in ref]
        )  # (n, n+m, m)
        self.c0 = np.stack([c / np.linalg.norm(c) for c in c0])  # (n, m)
        self.U = np.stack([sla.null_space(c[None, :]) for c in self.c0]).reshape(n, m, m - 1)
        self.n_free = n + n * (m - 1)

    def evaluate(self, z: np.ndarray, *, jac: bool = False):
        """Closed-loop quantities at ``z`` and, with ``jac``, their derivatives.

        Returns a dict with ``poles``, ``V`` (unnormalised eigenvectors as columns), ``G``,
        ``entries`` ((n, p): ``|(C v_i)_j| / ‖C v_i‖``), ``cost`` (:func:`quadratic_cost`,
        through the eigenbasis) and ``gain_norm`` (``‖G‖₂``); with ``jac`` also ``d_entries``
        ((n, p, 1 + (m − 1)): derivatives of mode ``i``'s entries by ``(δ_i, a_i)``, the only
        parameters they depend on), ``d_cost`` and ``d_gain`` (gradients over ``z``), and
        ``Vinv``, ``dvw`` for :meth:`gradient`.
        """
        n, m = self.n, self.m
        lam = self.ref + z[:n]
        a = z[n : n + n * (m - 1)].reshape(n, m - 1)
        Maug = np.empty((n, n + m, n + m))
        Maug[:, :n, :n] = self.A[None] - lam[:, None, None] * np.eye(n)[None]
        Maug[:, :n, n:] = self.B[None]
        Maug[:, n:, :] = np.transpose(self.N0, (0, 2, 1))
        rhs = np.zeros((n, n + m, m))
        rhs[:, n:, :] = np.eye(m)
        N = np.linalg.solve(Maug, rhs)  # [M(λ_i); N0_iᵀ] N_i = [0; I]
        c = self.c0 + np.einsum("ijk,ik->ij", self.U, a)
        vw = np.einsum("ijk,ik->ij", N, c)  # row i is [v_i; w_i]
        V, W = vw[:, :n].T, vw[:, n:].T
        CV = self.C @ V  # (p, n)
        norms = np.linalg.norm(CV, axis=0)
        entries = (np.abs(CV) / norms).T  # (n, p)
        # G = W V⁻¹  ⇔  Vᵀ Gᵀ = Wᵀ
        Vinv = np.linalg.solve(V, np.eye(n))
        G = W @ Vinv
        S = self.Q + G.T @ self.R @ G
        # Lyapunov equations through A_cl = V Λ V⁻¹, D_ij = 1 / (1 − λ_i λ_j):
        # X = A_clᵀ X A_cl + S  ⇒  X = V⁻ᵀ [(VᵀSV) ∘ D] V⁻¹;  J = trace(X)
        D = 1.0 / (1.0 - np.outer(lam, lam))
        X = Vinv.T @ ((V.T @ S @ V) * D) @ Vinv
        cost = float(np.trace(X))
        svd_u, svd_s, svd_vt = np.linalg.svd(G)
        out = {"poles": lam, "V": V, "G": G, "entries": entries, "cost": cost,
               "gain_norm": float(svd_s[0])}
        if not jac:
            return out

        # Entries: e = |u| / ‖u‖ with u = C v_i;  ∂e_j/∂u_k = sign(u_j) δ_jk/‖u‖ − |u_j| u_k/‖u‖³
        U_ = CV.T  # (n, p)
        de_du = (np.sign(U_)[:, :, None] * np.eye(U_.shape[1])[None] / norms[:, None, None]
                 - (np.abs(U_) / norms[:, None] ** 3)[:, :, None] * U_[:, None, :])
        # ∂[v; w]/∂δ_i = Maug⁻¹ [v_i; 0] (differentiating [M; N0ᵀ] N = [0; I], ∂M/∂λ = [−I, 0]);
        # ∂[v; w]/∂a_i = N_i U_i
        rhs_d = np.zeros((n, n + m))
        rhs_d[:, :n] = vw[:, :n]
        d_delta = np.linalg.solve(Maug, rhs_d[:, :, None])  # (n, n+m, 1)
        d_a = np.einsum("ijk,ikl->ijl", N, self.U)  # (n, n+m, m-1)
        dvw = np.concatenate([d_delta, d_a], axis=2)  # (n, n+m, 1+(m-1))
        dCv = np.einsum("pj,ijl->ipl", self.C, dvw[:, :n, :])  # (n, p, k)
        d_entries = np.einsum("ijk,ikl->ijl", de_du, dCv)

        # ∂J/∂G = 2 (BᵀXA_cl + RG) Y, Y = A_cl Y A_clᵀ + I = V [(V⁻¹V⁻ᵀ) ∘ D] Vᵀ
        A_cl = self.A + self.B @ G
        Y = V @ ((Vinv @ Vinv.T) * D) @ V.T
        H_cost = 2.0 * (self.B.T @ X @ A_cl + self.R @ G) @ Y
        # ∂σ_max/∂G = u₁ v₁ᵀ (top singular pair)
        H_gain = np.outer(svd_u[:, 0], svd_vt[0])
        out["Vinv"], out["dvw"] = Vinv, dvw
        out["d_entries"] = d_entries
        out["d_cost"] = self.gradient(H_cost, out)
        out["d_gain"] = self.gradient(H_gain, out)
        return out

    def gradient(self, H: np.ndarray, ev: dict) -> np.ndarray:
        """Gradient over ``z`` of a function of ``G`` alone with ``∂f/∂G = H``, at the point of
        ``ev`` (an :meth:`evaluate` result with ``jac=True``).

        ``dG = (dw_i − G dv_i) r_iᵀ`` with ``r_i`` row ``i`` of ``V⁻¹``, so
        ``⟨H, dG⟩ = (dw_i − G dv_i)ᵀ H r_i``.
        """
        n, G, dvw = self.n, ev["G"], ev["dvw"]
        h = H @ ev["Vinv"].T  # column i is H r_i
        per_mode = np.einsum("mi,imk->ik", h, dvw[:, n:, :] - np.einsum("mj,ijk->imk", G,
                                                                          dvw[:, :n, :]))
        return self._flatten(per_mode)

    def _flatten(self, per_mode: np.ndarray) -> np.ndarray:
        """(n, 1 + (m − 1)) per-mode derivatives → gradient over ``z = [δ, a]``."""
        return np.concatenate([per_mode[:, 0], per_mode[:, 1:].ravel()])


def start_coefficients(A0, B, ref, gen) -> list[np.ndarray]:
    """Null-space coefficients of the ``place`` design's eigenvectors (random if it fails)."""
    n, m = B.shape
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            G = -np.asarray(ssig.place_poles(A0, B, ref).gain_matrix)
        lam, V = np.linalg.eig(A0 + B @ G)
        order = np.argsort(lam.real)
        V = V[:, order].real
    except (ValueError, np.linalg.LinAlgError):
        return [gen.normal(size=m) for _ in range(n)]
    out = []
    for i, lam_i in enumerate(ref):
        N0 = sla.null_space(np.hstack([A0 - lam_i * np.eye(n), B]))
        c = N0.T @ np.concatenate([V[:, i], G @ V[:, i]])
        out.append(c if np.linalg.norm(c) > 1e-12 else gen.normal(size=m))
    return out
