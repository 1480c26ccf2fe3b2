"""The secure design's objective: how well a window sees ``x0`` once ``q`` sensors are lost.

For a closed loop ``A = V Λ V⁻¹`` with real poles, :class:`SensorLoss` gives ``σ_S``, the
smallest singular value of Φ (``horizon`` steps) without the rows of each set ``S`` of ``q``
sensors — :func:`secest.analysis.sensor_loss_conditioning` is its minimum — and the gradient of a
smooth minimum of ``log σ_S`` with respect to ``A``.
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["GRAM_RTOL", "SensorLoss"]

#: Below ``λ_min / λ_max`` of this, ``σ_S`` comes from an SVD of Φ_{−S} rather than the Gram
#: matrix (whose smallest eigenvalue is accurate to about ``ε λ_max`` only).
GRAM_RTOL = 1e-9


class SensorLoss:
    """``σ_S`` for every set ``S`` of ``q`` sensors lost for a whole window, with a gradient.

    ``σ_S² = λ_min(Σ_{k, i ∉ S} φ_{k,i} φ_{k,i}ᵀ)`` is computed from per-sensor Gram matrices
    (one ``n × n`` eigenproblem per set), and by an SVD of Φ_{−S} where the Gram matrix is too
    ill-conditioned for that (``λ_min < GRAM_RTOL · λ_max``: squaring lost the digits). With
    ``v`` its unit eigenvector and ``u = Φ_{−S} v / σ_S``, ``dσ_S = uᵀ dΦ_{−S} v``; through
    ``A = V Λ V⁻¹``, ``d(A^k) = V [(V⁻¹ dA V) ∘ D_k] V⁻¹`` with
    ``D_k[i, l] = Σ_{j<k} λ_i^j λ_l^{k−1−j}``, so ``∂σ_S/∂A = V⁻ᵀ W Vᵀ`` with
    ``W = Σ_k D_k ∘ (α_k βᵀ)``, ``α_k = (C V)ᵀ u_k`` (kept sensors), ``β = V⁻¹ v``.
    """

    def __init__(self, C: np.ndarray, horizon: int, q: int) -> None:
        self.C, self.T, self.q = C, horizon, q
        p = C.shape[0]
        self.sets = list(itertools.combinations(range(p), q))
        self.keep = np.ones((len(self.sets), p))  # 1 on kept sensors
        for s, lost in enumerate(self.sets):
            self.keep[s, list(lost)] = 0.0

    def sigmas(self, lam: np.ndarray, V: np.ndarray, Vinv: np.ndarray) -> np.ndarray:
        """``σ_S`` for every set, in the order of ``itertools.combinations``."""
        return self._solve(lam, V, Vinv)[0]

    def _solve(self, lam, V, Vinv):
        powers = lam[None, :] ** np.arange(self.T)[:, None]  # (T, n): λ^k
        CV = self.C @ V  # (p, n)
        Phi = (CV[None] * powers[:, None, :]) @ Vinv  # (T, p, n): C A^k
        gram_i = np.einsum("kpi,kpj->pij", Phi, Phi)  # (p, n, n) per sensor
        grams = np.einsum("sp,pij->sij", self.keep, gram_i)
        ev, evec = np.linalg.eigh(grams)
        sig = np.sqrt(np.clip(ev[:, 0], 0.0, None))
        v = evec[:, :, 0].copy()
        left: dict[int, np.ndarray] = {}  # set -> left singular vector (T, p), from an SVD
        for s in np.flatnonzero(ev[:, 0] < GRAM_RTOL * ev[:, -1]):
            keep = self.keep[s] > 0
            u, sv, vt = np.linalg.svd(Phi[:, keep, :].reshape(-1, lam.size), full_matrices=False)
            sig[s], v[s] = sv[-1], vt[-1]
            full = np.zeros((self.T, keep.size))
            full[:, keep] = u[:, -1].reshape(self.T, -1)
            left[s] = full
        return sig, v, left, Phi, CV, powers

    def smooth_min(self, lam: np.ndarray, V: np.ndarray, Vinv: np.ndarray, tau: float):
        """``(σ, f, ∂f/∂A)``: all ``σ_S`` and ``f = −τ log Σ_S exp(−log σ_S / τ)`` (a smooth
        minimum of ``log σ_S``, below the minimum by at most ``τ log(#sets)``) with its
        gradient with respect to ``A``."""
        sig, v, left, Phi, CV, powers = self._solve(lam, V, Vinv)
        with np.errstate(divide="ignore"):
            logs = np.log(sig)
        low = logs.min()
        w = np.exp(-(logs - low) / tau)
        f = low - tau * np.log(w.sum())
        w /= w.sum()
        active = w > 1e-10 * w.max()
        n, T = lam.size, self.T
        # D_0 = 0, D_{k+1}[i, l] = λ_l D_k[i, l] + λ_i^k
        D = np.zeros((T, n, n))
        for k in range(T - 1):
            D[k + 1] = D[k] * lam[None, :] + powers[k][:, None]
        W = np.zeros((n, n))
        for s in np.flatnonzero(active):
            # u = Φ_{−S} v / σ, per step (zero on lost sensors); the SVD's own where it was used
            u = left[s] if s in left else (Phi @ v[s]) * self.keep[s][None, :] / sig[s]
            alpha = u @ CV  # (T, n)
            beta = Vinv @ v[s]
            # ∂ log σ_S = ∂σ_S / σ_S, weighted by the smooth minimum's weights
            W += (w[s] / sig[s]) * np.einsum("kil,ki->il", D, alpha) * beta[None, :]
        return sig, f, Vinv.T @ W @ V.T
