"""Feedback gains: discrete LQR, pole placement, and a gain designed for secure estimation.

All gains use the convention ``u = G x`` (closed loop ``A0 + B G``; ``G = -K`` for the ``K`` of
textbooks). ``design_secure_gain`` places ``n`` distinct, positive, real poles near the LQR
design's and chooses the eigenvectors so that every one is seen by every sensor (Theorem 1's full
support), trading the smallest support margin against the closed-loop quadratic cost.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.optimize as sopt
import scipy.signal as ssig

from ._validation import (
    InputError,
    SecestWarning,
    as_array,
    as_covariance,
    as_int,
    as_positive_float,
    as_rng,
    freeze_arrays,
)
from .analysis import CorrectabilityReport, analyze
from .systems import LTISystem

__all__ = [
    "DARE_RTOL",
    "LQRResult",
    "PlacementResult",
    "SecureDesign",
    "lqr",
    "place",
    "quadratic_cost",
    "reference_poles",
    "design_secure_gain",
]

#: Relative residual ``‖DARE(P)‖ / max(‖P‖, 1)`` above which :func:`lqr` warns.
DARE_RTOL = 1e-8
#: Relative tolerance on constraints (cost and gain budgets) when a design is checked.
BUDGET_RTOL = 1e-6
#: The polishing phase of :func:`design_secure_gain` lowers the cost while keeping this
#: fraction of the best margin found.
POLISH_MARGIN = 0.99
_INNER_SLACK = 1e-4


# ----------------------------------------------------------------------------------------- checks
def _check_plant(A: object, B: object) -> tuple[np.ndarray, np.ndarray]:
    A = as_array("A", A, 2)
    if A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise InputError(f"A must be a non-empty square matrix; got shape {A.shape}")
    n = A.shape[0]
    B = as_array("B", B, 2, (n, None), labels=(f"n_states={n}", None))
    if B.shape[1] == 0:
        raise InputError("B must have at least one column (input); got 0 columns")
    return A, B


def _weight(name: str, W: object, size: int, label: str, *, definite: bool) -> np.ndarray:
    """A cost weight: the identity when None, otherwise a checked symmetric 2-D matrix."""
    if W is None:
        return np.eye(size)
    return as_covariance(name, W, size, definite=definite, label=label, matrix_only=True)


def _sorted_poles(lam: np.ndarray) -> np.ndarray:
    lam = np.asarray(lam, dtype=complex)
    return lam[np.lexsort((lam.imag, lam.real))]


# ------------------------------------------------------------------------------------------- cost
def quadratic_cost(A: object, B: object, G: object, Q: object = None, R: object = None) -> float:
    """Closed-loop quadratic cost ``J(G) = trace(X)`` of ``u = G x``.

    ``X`` solves the discrete Lyapunov equation ``X = (A + BG)ᵀ X (A + BG) + Q + Gᵀ R G``, so
    ``x0ᵀ X x0 = Σ_k x(k)ᵀ Q x(k) + u(k)ᵀ R u(k)`` and ``J`` is that sum's expectation for
    ``x0 ~ N(0, I)``. For the LQR gain ``X`` is the DARE solution ``P``, and ``J(G) ≥ trace(P)``
    for every stabilising ``G``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    G : array_like, shape (m, n)
    Q, R : array_like, optional
        State and input weights; identity when omitted.

    Returns
    -------
    float
        ``J(G)``; ``inf`` when ``A + BG`` is not Schur stable.

    Raises
    ------
    InputError
        If a matrix has the wrong shape or is not finite, or ``Q``/``R`` is not symmetric
        positive (semi)definite.
    """
    A, B = _check_plant(A, B)
    n, m = B.shape
    G = as_array("G", G, 2, (m, n), labels=(f"n_inputs={m}", f"n_states={n}"))
    Q = _weight("Q", Q, n, f"n_states={n}", definite=False)
    R = _weight("R", R, m, f"n_inputs={m}", definite=True)
    return _cost(A + B @ G, G, Q, R)


def _cost(A_cl: np.ndarray, G: np.ndarray, Q: np.ndarray, R: np.ndarray) -> float:
    if np.abs(np.linalg.eigvals(A_cl)).max() >= 1.0:
        return math.inf
    # X = A_clᵀ X A_cl + Q + Gᵀ R G
    X = sla.solve_discrete_lyapunov(A_cl.T, Q + G.T @ R @ G)
    return float(np.trace(X))


# -------------------------------------------------------------------------------------------- LQR
@dataclass(frozen=True, slots=True)
class LQRResult:
    """Discrete-time LQR design.

    Attributes
    ----------
    G : ndarray, shape (m, n)
        Gain of ``u = G x`` (``G = -(R + BᵀPB)⁻¹ BᵀPA``).
    A_closed : ndarray, shape (n, n)
        ``A + B G``.
    poles : ndarray, shape (n,), complex
        Eigenvalues of ``A_closed``, sorted by real then imaginary part.
    P : ndarray, shape (n, n)
        Stabilising solution of the DARE ``P = AᵀPA − AᵀPB (R + BᵀPB)⁻¹ BᵀPA + Q``.
    cost : float
        ``trace(P)``, the :func:`quadratic_cost` of ``G``.
    gain_norm : float
        Spectral norm ``‖G‖₂``.
    dare_residual : float
        ``‖DARE(P)‖_F / max(‖P‖_F, 1)``, checked against ``DARE_RTOL``.
    Q, R : ndarray
        The weights used.
    """

    G: np.ndarray
    A_closed: np.ndarray
    poles: np.ndarray
    P: np.ndarray
    cost: float
    gain_norm: float
    dare_residual: float
    Q: np.ndarray
    R: np.ndarray

    def __post_init__(self) -> None:
        freeze_arrays(self, "G", "A_closed", "poles", "P", "Q", "R")


def lqr(A: object, B: object, Q: object = None, R: object = None) -> LQRResult:
    """Infinite-horizon discrete LQR: minimise ``Σ x(k)ᵀ Q x(k) + u(k)ᵀ R u(k)``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    Q : array_like, shape (n, n), optional
        Symmetric positive semi-definite state weight; identity when omitted.
    R : array_like, shape (m, m), optional
        Symmetric positive definite input weight; identity when omitted.

    Returns
    -------
    LQRResult
        With the gain ``G`` of ``u = G x`` (``G = −K``).

    Raises
    ------
    InputError
        If a matrix has the wrong shape, ``Q``/``R`` are not symmetric semi-definite/definite, or
        the DARE has no stabilising solution (``(A, B)`` not stabilisable, or ``(A, Q)`` with an
        unobservable mode on the unit circle).

    Warns
    -----
    SecestWarning
        If the DARE residual exceeds ``DARE_RTOL``.

    Examples
    --------
    >>> import numpy as np
    >>> from secest.design import lqr
    >>> res = lqr(np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]]))
    >>> bool(np.all(np.abs(res.poles) < 1))
    True
    """
    A, B = _check_plant(A, B)
    n, m = B.shape
    Q = _weight("Q", Q, n, f"n_states={n}", definite=False)
    R = _weight("R", R, m, f"n_inputs={m}", definite=True)
    try:
        P = sla.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise InputError(
            f"the DARE for (A, B, Q, R) has no stabilising solution; expected (A, B) stabilisable "
            f"and no unobservable mode of (A, Q) on the unit circle ({err})"
        ) from err
    P = (P + P.T) / 2
    BtP = B.T @ P
    # K = (R + BᵀPB)⁻¹ BᵀPA, solved with Cholesky since R + BᵀPB is positive definite
    K = sla.solve(R + BtP @ B, BtP @ A, assume_a="pos")
    G = -K
    # DARE(P) = AᵀPA − P − AᵀPB K + Q
    residual = A.T @ P @ A - P - A.T @ P @ B @ K + Q
    rel = float(np.linalg.norm(residual) / max(np.linalg.norm(P), 1.0))
    if rel > DARE_RTOL:
        warnings.warn(
            f"lqr: DARE residual {rel:.2e} exceeds DARE_RTOL={DARE_RTOL:g}; the gain may be "
            "inaccurate",
            SecestWarning,
            stacklevel=2,
        )
    A_cl = A + B @ G
    return LQRResult(
        G=G,
        A_closed=A_cl,
        poles=_sorted_poles(np.linalg.eigvals(A_cl)),
        P=P,
        cost=float(np.trace(P)),
        gain_norm=float(np.linalg.norm(G, 2)),
        dare_residual=rel,
        Q=Q,
        R=R,
    )


# ---------------------------------------------------------------------------------- pole placement
@dataclass(frozen=True, slots=True)
class PlacementResult:
    """Pole placement by ``scipy.signal.place_poles``.

    Attributes
    ----------
    G : ndarray, shape (m, n)
        Gain of ``u = G x`` with ``eig(A + B G)`` the requested poles.
    A_closed : ndarray, shape (n, n)
    poles : ndarray, shape (n,), complex
        Eigenvalues of ``A_closed`` (computed afresh), sorted by real then imaginary part.
    requested_poles : ndarray, shape (n,), complex
        The requested poles, sorted the same way.
    pole_error : float
        ``max |poles − requested_poles|`` after sorting.
    gain_norm : float
        ``‖G‖₂``.
    """

    G: np.ndarray
    A_closed: np.ndarray
    poles: np.ndarray
    requested_poles: np.ndarray
    pole_error: float
    gain_norm: float

    def __post_init__(self) -> None:
        freeze_arrays(self, "G", "A_closed", "poles", "requested_poles")


def place(A: object, B: object, poles: object, *, method: str = "YT") -> PlacementResult:
    """Gain ``G`` of ``u = G x`` that places the eigenvalues of ``A + B G`` at ``poles``.

    A thin, checked front end to :func:`scipy.signal.place_poles` (which returns ``K`` for
    ``A − B K``; here ``G = −K``). It picks eigenvectors for robustness, not for secure
    estimation: with decoupled axes it keeps them decoupled (see :func:`design_secure_gain`).

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    poles : array_like, shape (n,)
        Real or complex poles (complex ones in conjugate pairs), none repeated more than
        ``rank(B)`` times.
    method : {"YT", "KNV0"}
        ``place_poles``'s algorithm.

    Returns
    -------
    PlacementResult

    Raises
    ------
    InputError
        If the shapes are wrong, ``poles`` has the wrong length, is not closed under
        conjugation, repeats a pole more than ``rank(B)`` times, or ``(A, B)`` cannot place them.

    Warns
    -----
    SecestWarning
        If the placed eigenvalues differ from the requested ones by more than ``1e-6`` relative.
    """
    A, B = _check_plant(A, B)
    n = A.shape[0]
    try:
        poles_arr = np.asarray(poles, dtype=complex)
    except (TypeError, ValueError) as err:
        raise InputError(f"poles must be a numeric array; got {type(poles).__name__}") from err
    if poles_arr.ndim != 1 or poles_arr.size != n:
        raise InputError(f"poles has shape {poles_arr.shape}; expected ({n},) (n_states={n})")
    if not np.isfinite(poles_arr).all():
        raise InputError("poles contains non-finite entries; expected finite values")
    if method not in ("YT", "KNV0"):
        raise InputError(f"method must be 'YT' or 'KNV0'; got {method!r}")
    requested = _sorted_poles(poles_arr)
    conj = _sorted_poles(np.conj(poles_arr))
    scale = max(1.0, float(np.abs(poles_arr).max()))
    if np.abs(requested - conj).max() > 1e-10 * scale:
        raise InputError("poles must come in complex-conjugate pairs; got an unpaired complex pole")
    if np.all(np.abs(poles_arr.imag) <= 1e-12 * scale):
        poles_arr = poles_arr.real
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # convergence notes; checked below
            fsf = ssig.place_poles(A, B, poles_arr, method=method)
    except (ValueError, np.linalg.LinAlgError) as err:
        raise InputError(f"place_poles cannot place these poles for (A, B): {err}") from err
    G = -np.asarray(fsf.gain_matrix, dtype=float)
    A_cl = A + B @ G
    placed = _sorted_poles(np.linalg.eigvals(A_cl))
    error = float(np.abs(placed - requested).max())
    if error > 1e-6 * scale:
        warnings.warn(
            f"place: placed poles differ from the requested ones by {error:.2e}",
            SecestWarning,
            stacklevel=2,
        )
    return PlacementResult(
        G=G,
        A_closed=A_cl,
        poles=placed,
        requested_poles=requested,
        pole_error=error,
        gain_norm=float(np.linalg.norm(G, 2)),
    )


# ------------------------------------------------------------------------------- reference poles
def reference_poles(
    poles: object, *, gap: float = 0.01, max_pole: float = 0.98, min_pole: float = 0.02
) -> np.ndarray:
    """Distinct positive real poles near the magnitudes of ``poles``.

    The sorted magnitudes ``r`` are moved as little as possible (least squares) to be at least
    ``gap`` apart (an isotonic regression of ``r_i − i·gap``), then shifted, if needed, into
    ``[min_pole, max_pole]``.

    Parameters
    ----------
    poles : array_like, shape (n,)
        Real or complex poles, e.g. an LQR design's.
    gap : float
        Smallest distance between two reference poles; reduced to fit ``n`` poles in the interval.
    max_pole, min_pole : float
        Interval the reference poles are kept in (``0 < min_pole < max_pole < 1``).

    Returns
    -------
    ndarray, shape (n,)
        Increasing, distinct, real poles.

    Raises
    ------
    InputError
        If ``poles`` is empty or not finite, or the interval is not inside ``(0, 1)``.

    Examples
    --------
    >>> from secest.design import reference_poles
    >>> reference_poles([0.9, 0.9, 0.5], gap=0.01).round(3).tolist()
    [0.5, 0.895, 0.905]
    """
    try:
        values = np.asarray(poles, dtype=complex)
    except (TypeError, ValueError) as err:
        raise InputError(f"poles must be a numeric array; got {type(poles).__name__}") from err
    mags = np.sort(as_array("poles", np.abs(values), 1))
    if mags.size == 0:
        raise InputError("poles must have at least one entry; got 0")
    gap = as_positive_float("gap", gap)
    max_pole, min_pole = as_positive_float("max_pole", max_pole), as_positive_float("min_pole",
                                                                                    min_pole)
    if not min_pole < max_pole < 1.0:
        raise InputError(f"expected 0 < min_pole < max_pole < 1; got min_pole={min_pole}, "
                         f"max_pole={max_pole}")
    n = mags.size
    if n > 1:
        gap = min(gap, 0.9 * (max_pole - min_pole) / (n - 1))
    steps = gap * np.arange(n)
    ref = _isotonic(mags - steps) + steps
    if ref[-1] > max_pole:
        ref -= ref[-1] - max_pole
    if ref[0] < min_pole:
        ref += min_pole - ref[0]
    return ref


def _isotonic(y: np.ndarray) -> np.ndarray:
    """Non-decreasing least-squares fit to ``y`` (pool adjacent violators)."""
    blocks: list[list[float]] = []  # [mean, weight]
    for value in y:
        blocks.append([float(value), 1.0])
        while len(blocks) > 1 and blocks[-2][0] > blocks[-1][0]:
            (m2, w2), (m1, w1) = blocks.pop(), blocks.pop()
            blocks.append([(m1 * w1 + m2 * w2) / (w1 + w2), w1 + w2])
    return np.concatenate([np.full(int(w), mean) for mean, w in blocks])


# --------------------------------------------------------------------------- secure gain design
@dataclass(frozen=True, slots=True)
class SecureDesign:
    """A feedback gain designed for secure estimation, with its LQR reference.

    Attributes
    ----------
    G : ndarray, shape (m, n)
        Gain of ``u = G x``.
    A_closed : ndarray, shape (n, n)
        ``A0 + B G``.
    poles : ndarray, shape (n,)
        Its eigenvalues (real, distinct, in ``(0, 1)``), increasing.
    reference_poles : ndarray, shape (n,)
        The poles the design was kept near.
    report : CorrectabilityReport
        :func:`secest.analyze` of ``(A_closed, C)``.
    margin : float
        Smallest support margin, ``min(report.margins)``.
    max_correctable : int or None
        ``report.max_correctable``.
    horizon : int or None
        ``report.horizon`` (Theorem 1's window for ``max_correctable``).
    cost : float
        :func:`quadratic_cost` of ``G``.
    cost_ratio : float
        ``cost / lqr.cost`` (``≥ 1``).
    gain_norm : float
        ``‖G‖₂``.
    gain_ratio : float
        ``gain_norm / lqr.gain_norm``.
    lqr : LQRResult
        The LQR design with the same ``Q``, ``R``.
    lqr_report : CorrectabilityReport
        :func:`secest.analyze` of ``(lqr.A_closed, C)``.
    success : bool
        Whether the design meets every requirement: Theorem 1 applies, every support is full
        (``= p``), and both budgets hold.
    message : str
        What was achieved, or which requirement failed.
    """

    G: np.ndarray
    A_closed: np.ndarray
    poles: np.ndarray
    reference_poles: np.ndarray
    report: CorrectabilityReport
    margin: float
    max_correctable: int | None
    horizon: int | None
    cost: float
    cost_ratio: float
    gain_norm: float
    gain_ratio: float
    lqr: LQRResult
    lqr_report: CorrectabilityReport
    success: bool
    message: str

    def __post_init__(self) -> None:
        freeze_arrays(self, "G", "A_closed", "poles", "reference_poles")

    def to_dict(self) -> dict:
        """Plain JSON-ready summary of the design and its LQR reference."""
        return {
            "success": self.success,
            "message": self.message,
            "secure": {
                "G": self.G.tolist(),
                "poles": self.poles.tolist(),
                "reference_poles": self.reference_poles.tolist(),
                "margin": self.margin,
                "max_correctable": self.max_correctable,
                "horizon": self.horizon,
                "cost": self.cost,
                "cost_ratio": self.cost_ratio,
                "gain_norm": self.gain_norm,
                "gain_ratio": self.gain_ratio,
                "report": self.report.to_dict(),
            },
            "lqr": {
                "G": self.lqr.G.tolist(),
                "poles": [[float(z.real), float(z.imag)] for z in self.lqr.poles],
                "margin": float(np.min(self.lqr_report.margins)),
                "max_correctable": self.lqr_report.max_correctable,
                "horizon": self.lqr_report.horizon,
                "cost": self.lqr.cost,
                "cost_ratio": 1.0,
                "gain_norm": self.lqr.gain_norm,
                "gain_ratio": 1.0,
                "report": self.lqr_report.to_dict(),
            },
        }


class _Eigenstructure:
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
        parameters they depend on), ``d_cost`` and ``d_gain`` (gradients over ``z``).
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
        # J and ‖G‖₂ depend on z only through G, so the chain rule through G is complete.
        # dG = (dw_i − G dv_i) r_iᵀ with r_i row i of V⁻¹  ⇒  ⟨H, dG⟩ = (dw_i − G dv_i)ᵀ H r_i
        d_cost = np.empty((n, dvw.shape[2]))
        d_gain = np.empty((n, dvw.shape[2]))
        for H, dst in ((H_cost, d_cost), (H_gain, d_gain)):
            h = H @ Vinv.T  # column i is H r_i
            for i in range(n):
                dv, dw = dvw[i, :n, :], dvw[i, n:, :]
                dst[i] = h[:, i] @ (dw - G @ dv)
        out["d_entries"] = d_entries
        out["d_cost"] = self._flatten(d_cost)
        out["d_gain"] = self._flatten(d_gain)
        return out

    def _flatten(self, per_mode: np.ndarray) -> np.ndarray:
        """(n, 1 + (m − 1)) per-mode derivatives → gradient over ``z = [δ, a]``."""
        return np.concatenate([per_mode[:, 0], per_mode[:, 1:].ravel()])


def design_secure_gain(
    A0: object,
    B: object,
    C: object,
    Q: object = None,
    R: object = None,
    *,
    poles: object = None,
    cost_budget: float = 2.0,
    gain_budget: float | None = 2.0,
    max_shift: float = 0.02,
    min_separation: float = 0.003,
    pole_gap: float = 0.01,
    n_starts: int = 3,
    maxiter: int = 300,
    polish: bool = True,
    rng: object = 0,
) -> SecureDesign:
    """Feedback gain whose closed loop suits secure estimation, near the LQR design.

    The closed loop ``A0 + B G`` gets ``n`` distinct, positive, real poles within ``max_shift``
    of reference poles, and eigenvectors ``v_i`` chosen to maximise the smallest support margin
    ``min_{i,j} |(C v_i)_j| / ‖C v_i‖₂`` subject to

    - ``cost_ratio = J(G) / J(G_lqr) ≤ cost_budget``, where ``J`` is :func:`quadratic_cost`
      (``trace X``, ``X = A_clᵀ X A_cl + Q + Gᵀ R G``: the expected LQR cost from
      ``x0 ~ N(0, I)``) and ``G_lqr`` is :func:`lqr` with the same ``Q``, ``R``;
    - ``‖G‖₂ ≤ gain_budget · ‖G_lqr‖₂`` (skipped when ``gain_budget`` is None);
    - neighbouring poles at least ``min_separation`` apart.

    A positive margin means full support, so Theorem 1 gives the most any design can reach,
    ``q = ⌈p/2 − 1⌉``. The budgets are the trade-off: a larger ``cost_budget`` buys a larger
    margin (better attack correction under noise) for worse control; the optimiser spends the
    whole budget when it helps the margin.

    Parameters
    ----------
    A0 : array_like, shape (n, n)
        Open-loop state matrix; ``(A0, B)`` must be controllable.
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
        The sensors the secure estimator will see.
    Q, R : array_like, optional
        LQR weights for the reference design and the cost; identity when omitted. (The
        quadrotor's weights are ``secest.models.quadrotor().Q`` and ``.R``; its
        ``design_secure_gain`` method passes them.)
    poles : array_like, shape (n,), optional
        Reference poles (distinct, real, in ``(0, 1)``); default :func:`reference_poles` of the
        LQR poles with ``gap=pole_gap`` and ``max_pole = 0.999 − max_shift``.
    cost_budget : float
        Largest allowed ``cost_ratio`` (``> 1``).
    gain_budget : float or None
        Largest allowed ``‖G‖₂ / ‖G_lqr‖₂``.
    max_shift : float
        How far each pole may move from its reference pole.
    min_separation : float
        Smallest distance kept between neighbouring poles (must be below the reference gap).
    pole_gap : float
        Spacing of the default reference poles.
    n_starts : int
        Number of optimiser starts (SLSQP from the ``place`` eigenvectors, perturbed at random).
    maxiter : int
        SLSQP iterations per start.
    polish : bool
        After the margin is maximised, lower the cost as far as keeping ``POLISH_MARGIN`` (99 %)
        of that margin allows (a second SLSQP run from the best start).
    rng : Generator, int or None
        Seed of the start perturbations; the result is deterministic for a given seed.

    Returns
    -------
    SecureDesign
        ``success`` is False (and ``message`` says why) when no start met every requirement;
        the best start is returned all the same.

    Raises
    ------
    InputError
        If a shape or weight is wrong, a budget is not sensible, the reference poles are not
        distinct, real and inside ``(0, 1)`` with room for ``max_shift``, or ``(A0, B)`` is not
        controllable at a reference pole.

    Notes
    -----
    ``scipy.signal.place_poles`` alone keeps decoupled axes decoupled (supports stay low). Here
    the eigenvector of pole ``λ_i`` is ``v_i = N_x(λ_i) c_i``, with ``[N_x; N_u]`` a basis of the
    null space of ``[A0 − λ_i I, B]``, and ``G = W V⁻¹`` (``W`` the ``N_u c_i``). SLSQP works on
    the pole shifts and the ``c_i`` (an epigraph form: maximise ``t`` with every normalised entry
    ``≥ t``), its start is the ``place`` design's eigenvectors, perturbed for each start; the
    cost inside the loop uses the eigenbasis (``X = V⁻ᵀ[(VᵀSV) ∘ 1/(1 − λ_iλ_j)]V⁻¹``). The
    reported numbers are recomputed independently (``eig``, ``solve_discrete_lyapunov``,
    :func:`secest.analyze`).

    Examples
    --------
    >>> from secest.models import quadrotor
    >>> quad = quadrotor()
    >>> d = quad.design_secure_gain("p_x", "p_y", "p_z", "theta_x", "theta_y")
    >>> d.max_correctable, d.margin > 0.05, d.cost_ratio <= 2.0
    (2, True, True)
    """
    A0, B = _check_plant(A0, B)
    n, m = B.shape
    C = as_array("C", C, 2, (None, n), labels=(None, f"n_states={n}"))
    if C.shape[0] == 0:
        raise InputError("C must have at least one row (sensor); got 0 rows")
    cost_budget = as_positive_float("cost_budget", cost_budget)
    if cost_budget <= 1.0:
        raise InputError(f"cost_budget must exceed 1 (LQR is the cost optimum); got {cost_budget}")
    if gain_budget is not None:
        gain_budget = as_positive_float("gain_budget", gain_budget)
    max_shift = as_positive_float("max_shift", max_shift)
    min_separation = float(as_positive_float("min_separation", min_separation))
    pole_gap = as_positive_float("pole_gap", pole_gap)
    n_starts = as_int("n_starts", n_starts, low=1)
    maxiter = as_int("maxiter", maxiter, low=1)
    gen = as_rng(rng)

    ref_lqr = lqr(A0, B, Q, R)
    Q, R = ref_lqr.Q, ref_lqr.R
    if poles is None:
        ref = reference_poles(ref_lqr.poles, gap=pole_gap, max_pole=0.999 - max_shift,
                              min_pole=max_shift + 1e-3)
    else:
        ref = _check_reference(poles, n, max_shift)
    if n > 1 and np.diff(ref).min() <= min_separation:
        raise InputError(
            f"min_separation={min_separation} must be below the smallest reference-pole gap "
            f"{np.diff(ref).min():.4g}"
        )
    for lam in ref:
        rank = np.linalg.matrix_rank(np.hstack([A0 - lam * np.eye(n), B]))
        if rank < n:
            raise InputError(
                f"(A0, B) is not controllable at the reference pole {lam:.6g}: rank "
                f"[A0 - λI, B] = {rank}; expected n_states={n}"
            )

    c0 = _start_coefficients(A0, B, ref, gen)
    es = _Eigenstructure(A0, B, C, Q, R, ref, c0)
    # budgets tightened a little inside the optimiser, so that its small infeasibilities stay
    # within the budgets the result is judged by
    problem = _Constraints(es, ref_lqr, cost_budget * (1 - _INNER_SLACK),
                           None if gain_budget is None else gain_budget * (1 - _INNER_SLACK),
                           min_separation)
    # SLSQP works on y = [δ / max_shift, a, t] so that every variable is of order one.
    scale = np.ones(es.n_free + 1)
    scale[:n] = max_shift
    y_bounds = [(-1.0, 1.0)] * n + [(None, None)] * (n * (m - 1))
    constraint = [{"type": "ineq", "fun": lambda y: problem.values(y * scale),
                   "jac": lambda y: problem.jacobian(y * scale) * scale}]
    grad_t = np.zeros(es.n_free + 1)
    grad_t[-1] = -1.0

    def solve(objective, gradient, z0, t_low):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sol = sopt.minimize(lambda y: objective(y * scale), z0 / scale,
                                jac=lambda y: gradient(y * scale) * scale, method="SLSQP",
                                bounds=y_bounds + [(t_low, 1.0)], constraints=constraint,
                                options={"maxiter": maxiter, "ftol": 1e-10})
        z = sol.x * scale
        try:
            G = es.evaluate(z[:-1])["G"]
        except np.linalg.LinAlgError:
            return None, z
        if not np.isfinite(G).all():
            return None, z
        return _assess(G, A0, B, C, Q, R, ref, ref_lqr, cost_budget, gain_budget), z

    # Phase 1: maximise t subject to every normalised entry >= t and the budgets.
    candidates = []
    for start in range(n_starts):
        spread = 0.02 if start == 0 else 0.1
        z0 = np.concatenate([np.zeros(n), gen.normal(scale=spread, size=n * (m - 1)), [0.0]])
        design, z = solve(lambda z: -z[-1], lambda z: grad_t, z0, 0.0)
        if design is not None:
            candidates.append((design, z))
    if not candidates:
        raise InputError("design_secure_gain: no start gave an invertible eigenvector matrix")
    # feasible first, then the largest margin, then the lowest cost
    best, z_best = max(candidates, key=lambda c: (c[0].success, c[0].margin, -c[0].cost_ratio))
    if not (polish and best.success):
        return best
    # Phase 2: the lowest cost that keeps POLISH_MARGIN of the margin.
    t_keep = POLISH_MARGIN * min(float(z_best[-1]), best.margin)
    z0 = z_best.copy()
    z0[-1] = max(z0[-1], t_keep)
    polished, _ = solve(problem.cost_ratio, problem.cost_ratio_grad, z0, t_keep)
    if polished is not None and polished.success and polished.cost_ratio < best.cost_ratio:
        return polished
    return best


class _Constraints:
    """SLSQP inequality constraints ``g(z) ≥ 0`` of the epigraph problem, with their Jacobian.

    ``z = [δ (n), a (n (m − 1)), t]``; rows: every normalised entry minus ``t`` (mode-major),
    the cost budget, the gain budget (if any), the pole separations. One evaluation is cached
    so that SLSQP's value and Jacobian calls at the same point share it.
    """

    FAIL = -1e3  # value of every constraint where the eigenvector matrix is singular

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
            row = n * p
            # cost_budget − J / J_lqr ≥ 0
            vals[row] = self.cost_budget - ev["cost"] / self.lqr.cost
            jac[row, :-1] = -ev["d_cost"] / self.lqr.cost
            row += 1
            if self.gain_budget is not None:
                # gain_budget − ‖G‖₂ / ‖G_lqr‖₂ ≥ 0
                vals[row] = self.gain_budget - ev["gain_norm"] / self.lqr.gain_norm
                jac[row, :-1] = -ev["d_gain"] / self.lqr.gain_norm
                row += 1
            # λ_{i+1} − λ_i − min_separation ≥ 0
            vals[row:] = np.diff(ev["poles"]) - self.min_sep
            idx = np.arange(n - 1)
            jac[row + idx, idx] = -1.0
            jac[row + idx, idx + 1] = 1.0
            bad = ~np.isfinite(vals) | ~np.isfinite(jac).all(axis=1)
            vals[bad], jac[bad] = self.FAIL, 0.0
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


def _check_reference(poles: object, n: int, max_shift: float) -> np.ndarray:
    try:
        arr = np.asarray(poles, dtype=complex)
    except (TypeError, ValueError) as err:
        raise InputError(f"poles must be a numeric array; got {type(poles).__name__}") from err
    if arr.ndim != 1 or arr.size != n:
        raise InputError(f"poles has shape {arr.shape}; expected ({n},) (n_states={n})")
    if not np.isfinite(arr).all() or np.abs(arr.imag).max() > 0:
        raise InputError("poles must be finite and real; got complex or non-finite entries")
    ref = np.sort(arr.real)
    if ref[0] - max_shift <= 0 or ref[-1] + max_shift >= 1:
        raise InputError(
            f"poles must lie in ({max_shift}, {1 - max_shift}) so that a shift of "
            f"max_shift={max_shift} keeps them in (0, 1); got [{ref[0]:.4g}, {ref[-1]:.4g}]"
        )
    if n > 1 and np.diff(ref).min() <= 0:
        raise InputError("poles must be distinct; got a repeated pole")
    return ref


def _start_coefficients(A0, B, ref, gen) -> list[np.ndarray]:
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


def _assess(G, A0, B, C, Q, R, ref, ref_lqr, cost_budget, gain_budget) -> SecureDesign:
    """Recompute every reported number independently and judge the requirements."""
    A_cl = A0 + B @ G
    p = C.shape[0]
    report = analyze(LTISystem(A_cl, C))
    lqr_report = analyze(LTISystem(ref_lqr.A_closed, C))
    poles = np.sort(np.linalg.eigvals(A_cl).real)
    cost = _cost(A_cl, G, Q, R)
    cost_ratio = cost / ref_lqr.cost
    gain_norm = float(np.linalg.norm(G, 2))
    gain_ratio = gain_norm / ref_lqr.gain_norm
    margin = float(np.min(report.margins))
    problems = []
    if not report.theorem_applies:
        problems.append("Theorem 1 does not apply (" + "; ".join(report.reasons[:-1]) + ")")
    if int(report.supports.min()) < p:
        problems.append(f"some support is below p={p} (min {int(report.supports.min())})")
    if cost_ratio > cost_budget * (1 + BUDGET_RTOL):
        problems.append(f"cost_ratio {cost_ratio:.4g} exceeds cost_budget={cost_budget:g}")
    if gain_budget is not None and gain_ratio > gain_budget * (1 + BUDGET_RTOL):
        problems.append(f"gain ratio {gain_ratio:.4g} exceeds gain_budget={gain_budget:g}")
    success = not problems
    if success:
        message = (f"full support on all {p} sensors: q={report.max_correctable}, margin "
                   f"{margin:.4g}, cost ratio {cost_ratio:.4g}, gain ratio {gain_ratio:.4g}")
    else:
        message = "; ".join(problems)
    return SecureDesign(
        G=G,
        A_closed=A_cl,
        poles=poles,
        reference_poles=ref,
        report=report,
        margin=margin,
        max_correctable=report.max_correctable,
        horizon=report.horizon,
        cost=cost,
        cost_ratio=cost_ratio,
        gain_norm=gain_norm,
        gain_ratio=gain_ratio,
        lqr=ref_lqr,
        lqr_report=lqr_report,
        success=success,
        message=message,
    )
